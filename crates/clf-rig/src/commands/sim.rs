//! `clf-rig sim`: the virtual rig in real time until Ctrl-C or SIGTERM.
//!
//! Prints one JSON line on stdout with the endpoints, e.g.
//! `{"odisi":"127.0.0.1:41234","motor":"/dev/pts/5","gauge":"/dev/pts/6","control":"127.0.0.1:41235","seed":1}`,
//! then serves: the simulated ODiSI (OMSP over TCP), XM430 (Dynamixel 2.0 on a pty) and DFG55
//! (GCL2 on a pty) all driven by one mechanics model, plus the JSON-lines control channel of
//! [`crate::sim_control`] (obstacle placement by test id, ground truth and markers streamed).
//! `--test` places the obstacle at start. Lines typed on stdin are operator commands as well
//! (`test cc5 [repetition]`, `clear`, `truth`, `stats`; the replies go to stderr so that stdout
//! keeps the single endpoints line). Logs go to stderr.
//!
//! The rig is [`rig_sim::devices::VirtualRig`], configured from the rig configuration by
//! [`virtual_rig_config`] (which `clf-rig record` uses for its in-process rig as well).

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use rig_sim::devices::{VirtualRig, VirtualRigConfig};
use rig_sim::servo::CurrentModel;
use rig_sim::{RigParams, TestId};

use crate::cli::SimArgs;
use crate::config::Config;
use crate::exit;
use crate::sim_control;

/// The virtual rig for a rig configuration: the `[virtual_rig]` seed and strain rate, the servo
/// at `motor.baud` on a ball screw of `motor.lead_mm_per_rev`, the interrogator on any free port
/// of 127.0.0.1, no obstacle at start.
///
/// Beyond rig-sim's defaults: the strain stream has no sequence gaps of its own (gaps are
/// injected on the interrogator's handle), the gauge replies after 1 ms, imitates its 115 200
/// baud line to the microsecond on its own thread and draws its noise from the rig's seed, the
/// probe compliance is the rig model's own, and the servo's load current is the tendon torque
/// through the XM430-W350's torque constant (about 1.3 N·m/A at 12 V: 4.1 N·m stall at 2.3 A,
/// read off the e-manual's performance graph, an estimate) with no no-load part.
pub fn virtual_rig_config(config: &Config) -> anyhow::Result<VirtualRigConfig> {
    let mut params = RigParams::default();
    params.tendon.screw_lead_mm_per_rev = config.motor.lead_mm_per_rev;
    let compliance = params.probe.compliance_mm_per_n;
    let seed = config.virtual_rig.seed;
    let mut vr = VirtualRigConfig {
        params,
        seed,
        odisi_bind: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        strain_rate_hz: config.virtual_rig.strain_rate_hz,
        test: None,
        gauge: gauge::sim::SimConfig {
            wire: Some(gauge::sim::WireModel { baud: 115_200 }),
            precise_timing: true,
            reply_latency: std::time::Duration::from_millis(1),
            seed,
            // The rig model's probe compliance (the virtual rig takes it from the gauge).
            stiffness_n_per_mm: if compliance > 0.0 {
                1.0 / compliance
            } else {
                0.0
            },
            ..gauge::sim::SimConfig::default()
        },
        current: CurrentModel {
            no_load_ma: 0.0,
            torque_constant_nm_per_a: 1.3,
            efficiency: 1.0,
            lead_mm_per_rev: config.motor.lead_mm_per_rev,
        },
        missed_frames: false,
        gauge_thread: true,
        ..VirtualRigConfig::default()
    };
    vr.set_motor_baud(config.motor.baud)?;
    Ok(vr)
}

pub fn run(args: SimArgs) -> anyhow::Result<ExitCode> {
    let mut config = match &args.config {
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
    if let Some(seed) = args.seed {
        config.virtual_rig.seed = seed;
    }
    let mut options = virtual_rig_config(&config).map_err(exit::usage)?;
    options.strain_rate_hz = strain_rate_hz;
    options.odisi_bind = std::net::SocketAddr::from(([127, 0, 0, 1], args.odisi_port));
    options.test = Some(test);
    let seed = options.seed;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let vr = VirtualRig::start(options)
            .await
            .context("starting the virtual rig")?;
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", args.control_port))
            .await
            .with_context(|| format!("binding the control port {}", args.control_port))?;
        let control = listener.local_addr()?.to_string();
        let ep = vr.endpoints();
        let line = serde_json::json!({
            "odisi": ep.odisi,
            "motor": ep.motor,
            "gauge": ep.gauge,
            "seed": seed,
            "control": control,
        });
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{line}")?;
            out.flush()?;
        }
        tracing::info!("virtual rig running (obstacle at {test}, seed {seed}); Ctrl-C to stop");
        let server = tokio::spawn(sim_control::serve(listener, vr.rig().clone()));
        let console = tokio::spawn(operator_console(vr.rig().clone()));
        wait_for_stop().await;
        server.abort();
        console.abort();
        let stats = vr.stats();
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

/// Operator commands typed on stdin (rig-sim's text commands), until stdin closes.
async fn operator_console(rig: rig_sim::virtual_rig::SharedRig) {
    use rig_sim::devices::OperatorCommand;
    use tokio::io::AsyncBufReadExt;
    let mut lines = tokio::io::BufReader::new(tokio::io::stdin()).lines();
    while let Ok(Some(line)) = lines.next_line().await {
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
