//! The virtual rig in this process: the [`rig_sim`] mechanics shared by a simulated ODiSI on
//! `127.0.0.1`, a simulated XM430 and a simulated DFG55 on ptys.
//!
//! The servo's motion drives the mechanics (its position at each request time, read from the
//! servo simulator), the mechanics drive strain, gauge force and markers, and the tendon tension
//! goes back to the servo as its load current. `clf-rig sim` serves one of these until Ctrl-C;
//! `clf-rig record` with `rig.kind = "virtual"` and no endpoints starts one in-process.
//!
//! A tap on the servo's side of the motor pty timestamps every Goal Position write as it arrives
//! on the simulated wire, so the stop latency (gauge reply → stop command on the servo's wire) is
//! measured where it matters.

use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};

use actuator::control_table as ct;
use actuator::protocol::{PacketFinder, ParsedInstruction};
use rig_sim::virtual_rig::{MotorSource, RigForce, SharedRig, StepConfig};
use rig_sim::{Rig, RigParams, TestId};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// Host time now, ns since the Unix epoch.
pub fn now_ns() -> u64 {
    odisi::system_now_ns()
}

/// How to build the virtual rig.
#[derive(Debug, Clone)]
pub struct VirtualRigOptions {
    pub seed: u64,
    pub strain_rate_hz: f64,
    /// TCP port of the simulated interrogator on 127.0.0.1 (0: any free port).
    pub odisi_port: u16,
    /// Baud rate of the simulated servo (its replies are paced like that wire).
    pub motor_baud: u32,
    pub lead_mm_per_rev: f64,
    /// Obstacle placement at start.
    pub test: Option<TestId>,
    /// Imitate the gauge's 115 200 baud line timing precisely (spins a little CPU per poll).
    pub precise_gauge_timing: bool,
}

impl Default for VirtualRigOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            strain_rate_hz: 100.0,
            odisi_port: 0,
            motor_baud: 1_000_000,
            lead_mm_per_rev: 2.0,
            test: None,
            precise_gauge_timing: true,
        }
    }
}

/// A Goal Position write seen on the servo's wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalWrite {
    /// Host time the packet was complete on the servo's side, ns.
    pub wire_time_ns: u64,
    pub ticks: i32,
}

/// The running virtual rig. Dropping it stops every simulator.
pub struct VirtualRig {
    pub rig: SharedRig,
    pub odisi: odisi::SimHandle,
    pub odisi_addr: String,
    pub motor: actuator::sim::SimHandle,
    pub motor_path: String,
    pub gauge: gauge::SimHandle,
    pub gauge_path: String,
    pub params: RigParams,
    pub seed: u64,
    goal_writes: Arc<Mutex<Vec<GoalWrite>>>,
    force_offset: Arc<AtomicU64>,
    odisi_server: odisi::SimServer,
    motor_task: tokio::task::JoinHandle<std::io::Result<()>>,
    _motor_guard: gauge::sim::PtyGuard,
    gauge_thread: Option<std::thread::JoinHandle<()>>,
    _gauge_guard: gauge::sim::PtyGuard,
}

impl Drop for VirtualRig {
    fn drop(&mut self) {
        self.odisi_server.abort();
        self.motor_task.abort();
        self.gauge.shutdown();
        if let Some(t) = self.gauge_thread.take() {
            let _ = t.join();
        }
    }
}

/// Baud Rate(8) code of the XM430 for a baud rate.
pub fn baud_code(baud: u32) -> Option<u8> {
    crate::config::XM430_BAUDS
        .iter()
        .position(|b| *b == baud)
        .and_then(|i| u8::try_from(i).ok())
}

/// Tendon tension → servo load current, mA per N: the torque on a ball screw of lead `l` is
/// `T l / 2π`, and the XM430-W350's torque constant is about 1.3 N·m/A at 12 V (stall torque
/// 4.1 N·m at 2.3 A, from the e-manual's performance graph; an estimate).
pub fn load_ma_per_n(lead_mm_per_rev: f64) -> f64 {
    let torque_nm_per_n = lead_mm_per_rev * 1e-3 / std::f64::consts::TAU;
    torque_nm_per_n / 1.3 * 1e3
}

struct ServoMotor {
    sim: actuator::sim::SimHandle,
    home_ticks: f64,
    ma_per_n: f64,
}

impl MotorSource for ServoMotor {
    fn position_ticks(&mut self, t_ns: u64) -> f64 {
        self.sim.snapshot_at(t_ns).position_exact - self.home_ticks
    }
    fn report_tension(&mut self, tension_n: f64) {
        self.sim.set_load_current_ma(tension_n * self.ma_per_n);
    }
}

/// The gauge's force source: the rig's true axial force plus an injectable offset (a fault
/// standing for someone pressing on the probe, or a load spike).
struct GaugeForce {
    rig: RigForce,
    offset: Arc<AtomicU64>,
}

impl gauge::ForceSource for GaugeForce {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self.rig.force_n(t_ns) + f64::from_bits(self.offset.load(Ordering::Relaxed))
    }
}

struct RigStrain {
    rig: SharedRig,
    gauges: usize,
    buf: Vec<f64>,
    quality: Vec<f32>,
}

impl odisi::StrainSource for RigStrain {
    fn layout(&self) -> odisi::SensorLayout {
        let mut l = odisi::SensorLayout::robot();
        for s in &mut l.sensors {
            s.gauge_count = self.gauges;
        }
        l
    }
    fn sample(&mut self, _channel: u8, t_ns: u64, strain: &mut Vec<f32>, quality: &mut Vec<f32>) {
        self.buf.clear();
        self.quality.clear();
        // The rig's own "missed frame" and clock jitter are not passed on: the simulated
        // interrogator numbers what it sends, and its sequence gaps are injected on its handle.
        let _ = self.rig.strain(t_ns, &mut self.buf, &mut self.quality);
        #[allow(clippy::cast_possible_truncation)] // µε fit f32 (the wire format)
        strain.extend(self.buf.iter().map(|v| *v as f32));
        quality.extend_from_slice(&self.quality);
    }
}

/// Timestamps Goal Position writes arriving at the simulated servo.
struct WireTap<P> {
    inner: P,
    finder: PacketFinder,
    writes: Arc<Mutex<Vec<GoalWrite>>>,
}

impl<P: AsyncRead + Unpin> AsyncRead for WireTap<P> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        if let Poll::Ready(Ok(())) = r {
            let t = now_ns();
            let new = buf.filled().get(before..).unwrap_or_default().to_vec();
            let this = &mut *self;
            this.finder.push(&new);
            while let Some(p) = this.finder.next_packet() {
                let Ok(p) = p else { continue };
                if let Ok(ParsedInstruction::Write { addr, data }) = p.instruction()
                    && addr == ct::GOAL_POSITION.addr
                    && let Some(b) = data.get(..4)
                {
                    let ticks = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    if let Ok(mut w) = this.writes.lock() {
                        w.push(GoalWrite {
                            wire_time_ns: t,
                            ticks,
                        });
                    }
                }
            }
        }
        r
    }
}

impl<P: AsyncWrite + Unpin> AsyncWrite for WireTap<P> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

impl VirtualRig {
    /// Start the simulators (needs a tokio runtime).
    pub async fn start(o: &VirtualRigOptions) -> anyhow::Result<Self> {
        let mut params = RigParams::default();
        params.tendon.screw_lead_mm_per_rev = o.lead_mm_per_rev;
        let rig = Rig::new(params.clone(), o.seed)?;
        let gauges = rig.layout().centres_mm.len();

        let baud_code = baud_code(o.motor_baud)
            .ok_or_else(|| anyhow::anyhow!("the XM430 has no baud rate {}", o.motor_baud))?;
        let motor = actuator::sim::SimHandle::new(actuator::sim::SimConfig {
            baud_code,
            ..actuator::sim::SimConfig::default()
        });
        let home_ticks = motor.snapshot().position_exact;
        let shared = SharedRig::new(
            rig,
            ServoMotor {
                sim: motor.clone(),
                home_ticks,
                ma_per_n: load_ma_per_n(o.lead_mm_per_rev),
            },
            StepConfig::default(),
        );
        if o.test.is_some() {
            shared.set_test(o.test, 1)?;
        }

        let (master, motor_path, motor_guard) = gauge::sim::Pty::open()?.into_parts()?;
        let goal_writes = Arc::new(Mutex::new(Vec::new()));
        let tap = WireTap {
            inner: master,
            finder: PacketFinder::new(),
            writes: goal_writes.clone(),
        };
        let motor_task = tokio::spawn(actuator::sim::serve(
            tap,
            motor.clone(),
            actuator::sim::ServeOptions {
                pacing: actuator::sim::Pacing::Wire,
                capture: None,
            },
        ));

        let gauge_cfg = gauge::SimConfig {
            wire: Some(gauge::sim::WireModel { baud: 115_200 }),
            precise_timing: o.precise_gauge_timing,
            reply_latency: std::time::Duration::from_millis(1),
            seed: o.seed,
            ..gauge::SimConfig::default()
        };
        let force_offset = Arc::new(AtomicU64::new(0f64.to_bits()));
        let sim = gauge::Simulator::new(
            gauge_cfg,
            GaugeForce {
                rig: RigForce(shared.clone()),
                offset: force_offset.clone(),
            },
            Arc::new(gauge::SystemClock),
        );
        let gauge_handle = sim.handle();
        let (gmaster, gauge_path, gauge_guard) = gauge::sim::Pty::open()?.into_blocking();
        let gauge_thread =
            std::thread::Builder::new()
                .name("dfg55-sim".into())
                .spawn(move || {
                    if let Err(e) = sim.serve_blocking(gmaster) {
                        tracing::debug!("simulated gauge ended: {e}");
                    }
                })?;

        let odisi_server = odisi::SimServer::spawn(
            odisi::SimConfig {
                bind: std::net::SocketAddr::from(([127, 0, 0, 1], o.odisi_port)),
                rate_hz: o.strain_rate_hz,
                ..odisi::SimConfig::default()
            },
            RigStrain {
                rig: shared.clone(),
                gauges,
                buf: Vec::new(),
                quality: Vec::new(),
            },
        )
        .await?;
        let odisi_addr = odisi_server.local_addr().to_string();
        Ok(Self {
            rig: shared,
            odisi: odisi_server.handle(),
            odisi_addr,
            motor,
            motor_path,
            gauge: gauge_handle,
            gauge_path,
            params,
            seed: o.seed,
            goal_writes,
            force_offset,
            odisi_server,
            motor_task,
            _motor_guard: motor_guard,
            gauge_thread: Some(gauge_thread),
            _gauge_guard: gauge_guard,
        })
    }

    /// Add `offset_n` to the force the gauge measures (fault injection; 0 heals).
    pub fn set_force_offset_n(&self, offset_n: f64) {
        self.force_offset
            .store(offset_n.to_bits(), Ordering::Relaxed);
    }

    /// Goal Position writes seen on the servo's wire since the last call.
    pub fn take_goal_writes(&self) -> Vec<GoalWrite> {
        self.goal_writes
            .lock()
            .map(|mut w| std::mem::take(&mut *w))
            .unwrap_or_default()
    }

    /// The endpoints line `clf-rig sim` prints.
    pub fn endpoints_json(&self, control: Option<&str>) -> serde_json::Value {
        let mut v = serde_json::json!({
            "odisi": self.odisi_addr,
            "motor": self.motor_path,
            "gauge": self.gauge_path,
            "seed": self.seed,
        });
        if let (Some(c), Some(m)) = (control, v.as_object_mut()) {
            m.insert("control".into(), serde_json::Value::String(c.into()));
        }
        v
    }
}
