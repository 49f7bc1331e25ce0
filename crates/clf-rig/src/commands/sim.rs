//! `clf-rig sim`: the virtual rig in real time until Ctrl-C or SIGTERM.
//!
//! Prints one JSON line on stdout with the endpoints, e.g.
//! `{"odisi":"127.0.0.1:41234","motor":"/dev/pts/5","gauge":"/dev/pts/6","control":"127.0.0.1:41235","token":"9f3c…","seed":1}`,
//! then serves: the simulated ODiSI (OMSP over TCP), XM430 (Dynamixel 2.0 on a pty) and DFG55
//! (GCL2 on a pty) all driven by one mechanics model, plus the JSON-lines control channel of
//! [`crate::sim_control`] (obstacle placement by test id, ground truth and markers streamed),
//! which serves only clients that present `token` (fresh random bits per run; pass it to
//! `record`/`infer` as `--sim-token` or `CLF_RIG_SIM_TOKEN`).
//! `--test` places the obstacle at start. Lines typed on stdin are operator commands as well
//! (`test cc5 [repetition]`, `clear`, `truth`, `stats`; the replies go to stderr so that stdout
//! keeps the single endpoints line). Logs go to stderr.
//!
//! The rig is [`rig_sim::devices::VirtualRig`], configured from the rig configuration by
//! [`crate::rig::virtual_rig_config`] (which `clf-rig record` uses for its in-process rig as
//! well): the servo at `motor.baud` on `motor.lead_mm_per_rev`, the gauge's line at
//! `gauge.baud`, the `[virtual_rig]` seed and strain rate.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use rig_sim::TestId;
use rig_sim::devices::VirtualRig;

use crate::cli::SimArgs;
use crate::config::Config;
use crate::signals::OperatorSignals;
use crate::{exit, rig, sim_control};

/// The rig `sim` simulates: the configuration (`--config`, or the built-in one) with `--seed`
/// and `--strain-rate-hz` applied, checked as a whole.
pub fn rig_config(args: &SimArgs) -> anyhow::Result<Config> {
    rig::apply(rig::load(args.config.as_deref())?, |c| {
        if let Some(seed) = args.seed {
            c.virtual_rig.seed = seed;
        }
        if let Some(hz) = args.strain_rate_hz {
            c.virtual_rig.strain_rate_hz = hz;
        }
    })
}

pub fn run(args: SimArgs) -> anyhow::Result<ExitCode> {
    let config = rig_config(&args)?;
    let test: TestId = args
        .test
        .parse()
        .map_err(|e| exit::usage(anyhow::anyhow!("--test {}: {e}", args.test)))?;
    let mut options = rig::virtual_rig_config(&config).map_err(exit::usage)?;
    options.odisi_bind = std::net::SocketAddr::from(([127, 0, 0, 1], args.odisi_port));
    options.test = Some(test);
    let seed = options.seed;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = rt.block_on(async move {
        let mut signals = OperatorSignals::listen().context("installing the Ctrl-C handler")?;
        let vr = VirtualRig::start(options)
            .await
            .context("starting the virtual rig")?;
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", args.control_port))
            .await
            .with_context(|| format!("binding the control port {}", args.control_port))?;
        let control = listener.local_addr()?.to_string();
        let token = sim_control::new_token().context("drawing the control token")?;
        let ep = vr.endpoints();
        let line = serde_json::json!({
            "odisi": ep.odisi,
            "motor": ep.motor,
            "gauge": ep.gauge,
            "seed": seed,
            "control": control,
            "token": token,
        });
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{line}")?;
            out.flush()?;
        }
        tracing::info!("virtual rig running (obstacle at {test}, seed {seed}); Ctrl-C to stop");
        let server = tokio::spawn(sim_control::serve(listener, vr.rig().clone(), token));
        let view = crate::live_view::start(
            args.live.live,
            "clf-rig sim",
            &[recording::Topic::ContactTruth, recording::Topic::Markers],
        )?;
        let view_task = view
            .as_ref()
            .map(|v| tokio::spawn(serve_live(vr.rig().clone(), v.sender())));
        let console = tokio::spawn(operator_console(vr.rig().clone()));
        signals.next().await;
        server.abort();
        console.abort();
        if let Some(t) = view_task {
            t.abort();
        }
        if let Some(v) = view {
            tracing::info!("{}", crate::live_view::summary(v).0.trim_end());
        }
        let stats = vr.stats();
        tracing::info!(
            "virtual rig stopped: {} solves, {} reused, {} failed",
            stats.steps,
            stats.reused,
            stats.solve_failures
        );
        drop(vr);
        Ok::<_, anyhow::Error>(())
    });
    // The console's read of stdin sits on a blocking thread that only a line or EOF ends: do
    // not wait for it (a stop would otherwise hang until Enter is pressed).
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    result?;
    Ok(exit::code(exit::OK))
}

/// Operator commands typed on stdin (rig-sim's text commands), until stdin closes. A line
/// that is not UTF-8 or too long is refused and the console goes on.
/// `--live`: the newest truth and a marker frame every 20 ms (50 Hz, the rig's own truth rate at
/// most), read without taking anything from the control channel's stream.
async fn serve_live(rig: rig_sim::virtual_rig::SharedRig, view: live::LiveSender) {
    let mut iv = tokio::time::interval(std::time::Duration::from_millis(20));
    let (mut last, mut frame) = (0u64, 0u64);
    loop {
        iv.tick().await;
        if let Some(t) = rig.latest_truth()
            && t.host_time_ns != last
        {
            last = t.host_time_ns;
            let line = sim_control::TruthLine::from(&t);
            view.offer(crate::messages::contact_truth(&line).into());
        }
        let now = odisi::system_now_ns();
        frame += 1;
        let m = sim_control::MarkerLine::new(now, frame, rig.markers(now));
        view.offer(crate::messages::markers(m).into());
    }
}

async fn operator_console(rig: rig_sim::virtual_rig::SharedRig) {
    use rig_sim::devices::OperatorCommand;
    use sim_control::{LineRead, MAX_LINE, read_line_bounded};
    let mut input = tokio::io::BufReader::new(tokio::io::stdin());
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match read_line_bounded(&mut input, &mut buf, MAX_LINE).await {
            Ok(LineRead::Line) => {}
            Ok(LineRead::TooLong) => {
                tracing::error!("console: line longer than {MAX_LINE} bytes ignored");
                // Skip the rest of that line.
                loop {
                    buf.clear();
                    match read_line_bounded(&mut input, &mut buf, MAX_LINE).await {
                        Ok(LineRead::TooLong) => continue,
                        Ok(LineRead::Line) => break,
                        Ok(LineRead::Eof) | Err(_) => return,
                    }
                }
                continue;
            }
            Ok(LineRead::Eof) => return,
            Err(e) => {
                tracing::error!("console: {e}");
                return;
            }
        }
        let Ok(line) = std::str::from_utf8(&buf) else {
            tracing::error!("console: a line that is not UTF-8 was ignored");
            continue;
        };
        if line.trim().is_empty() {
            continue;
        }
        let reply = match line.parse::<OperatorCommand>() {
            Ok(OperatorCommand::Test { test, repetition }) => rig
                .set_test(Some(test), repetition)
                .map(|()| format!("obstacle at {test}, repetition {repetition}")),
            Ok(OperatorCommand::Clear) => rig
                .set_test(None, 1)
                .map(|()| "obstacle removed".to_string()),
            Ok(OperatorCommand::Truth) => {
                Ok(serde_json::to_string(&rig.latest_truth()).unwrap_or_default())
            }
            Ok(OperatorCommand::Stats) => {
                Ok(serde_json::to_string(&rig.stats()).unwrap_or_default())
            }
            Err(e) => Ok(e.to_string()),
        };
        match reply {
            Ok(r) => tracing::info!("{r}"),
            Err(e) => tracing::error!("{e}"),
        }
    }
}
