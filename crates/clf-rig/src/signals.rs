//! The one Ctrl-C / SIGTERM handler of every command: each signal is an operator stop.
//!
//! `record` treats the first as "stop, return, finish the file" and a second during the return
//! as "torque off"; `infer` and `sim` end on the first.

use tokio::sync::mpsc;

/// Operator stops from Ctrl-C (SIGINT) and SIGTERM, one message per signal, for as long as this
/// value lives. Must be made inside a tokio runtime.
pub struct OperatorSignals {
    rx: mpsc::Receiver<()>,
    task: tokio::task::JoinHandle<()>,
}

impl OperatorSignals {
    /// Start listening. The handlers are installed before this returns, so a signal sent after
    /// it is never missed.
    pub fn listen() -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel(8);
        #[cfg(unix)]
        let task = {
            use tokio::signal::unix::{SignalKind, signal};
            let mut term = signal(SignalKind::terminate())?;
            let mut int = signal(SignalKind::interrupt())?;
            tokio::spawn(async move {
                loop {
                    tokio::select! {
                        r = int.recv() => if r.is_none() { return },
                        r = term.recv() => if r.is_none() { return },
                    }
                    if tx.send(()).await.is_err() {
                        return;
                    }
                }
            })
        };
        #[cfg(not(unix))]
        let task = tokio::spawn(async move {
            while tokio::signal::ctrl_c().await.is_ok() {
                if tx.send(()).await.is_err() {
                    return;
                }
            }
        });
        Ok(Self { rx, task })
    }

    /// The next operator stop (pending forever if the handlers are gone).
    pub async fn next(&mut self) {
        if self.rx.recv().await.is_none() {
            std::future::pending::<()>().await;
        }
    }
}

impl Drop for OperatorSignals {
    fn drop(&mut self) {
        self.task.abort();
    }
}
