//! `clf-rig sim`: the virtual rig in real time until Ctrl-C or SIGTERM.
//!
//! Prints one JSON line on stdout with the endpoints, e.g.
//! `{"odisi":"127.0.0.1:41234","motor":"/dev/pts/5","gauge":"/dev/pts/6","control":"127.0.0.1:41235","seed":1}`,
//! then serves: the simulated ODiSI (OMSP over TCP), XM430 (Dynamixel 2.0 on a pty) and DFG55
//! (GCL2 on a pty) all driven by one mechanics model, plus the JSON-lines control channel of
//! [`crate::sim_control`] (obstacle placement by test id, ground truth and markers streamed).
//! `--test` places the obstacle at start. Logs go to stderr.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use rig_sim::TestId;

use crate::cli::SimArgs;
use crate::config::Config;
use crate::exit;
use crate::sim_control;
use crate::virtual_rig::{VirtualRig, VirtualRigOptions};

pub fn run(args: SimArgs) -> anyhow::Result<ExitCode> {
    let config = match &args.config {
        Some(p) => Config::load(p).map_err(exit::usage)?,
        None => Config::default(),
    };
    let test: TestId = args
        .test
        .parse()
        .map_err(|e| exit::usage(anyhow::anyhow!("--test {}: {e}", args.test)))?;
    let strain_rate_hz = args
        .strain_rate_hz
        .unwrap_or(config.virtual_rig.strain_rate_hz);
    if !(strain_rate_hz.is_finite() && strain_rate_hz > 0.0 && strain_rate_hz <= 1000.0) {
        return Err(exit::usage(anyhow::anyhow!(
            "--strain-rate-hz must be in (0, 1000], got {strain_rate_hz}"
        )));
    }
    let options = VirtualRigOptions {
        seed: args.seed.unwrap_or(config.virtual_rig.seed),
        strain_rate_hz,
        odisi_port: args.odisi_port,
        motor_baud: config.motor.baud,
        lead_mm_per_rev: config.motor.lead_mm_per_rev,
        test: Some(test),
        precise_gauge_timing: true,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let vr = VirtualRig::start(&options)
            .await
            .context("starting the virtual rig")?;
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", args.control_port))
            .await
            .with_context(|| format!("binding the control port {}", args.control_port))?;
        let control = listener.local_addr()?.to_string();
        let line = vr.endpoints_json(Some(&control));
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{line}")?;
            out.flush()?;
        }
        tracing::info!(
            "virtual rig running (obstacle at {test}, seed {}); Ctrl-C to stop",
            options.seed
        );
        let server = tokio::spawn(sim_control::serve(listener, vr.rig.clone()));
        wait_for_stop().await;
        server.abort();
        let stats = vr.rig.stats();
        tracing::info!(
            "virtual rig stopped: {} solves, {} reused, {} failed",
            stats.steps,
            stats.reused,
            stats.solve_failures
        );
        drop(vr);
        Ok::<_, anyhow::Error>(())
    })?;
    Ok(exit::code(exit::OK))
}

async fn wait_for_stop() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
