//! The command line, declared with clap's derive API. Parsing only: each subcommand's work lives
//! in its own file under [`crate::commands`].

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use serde::Serialize;

/// Acquisition and inference for a continuum robot with a distributed fiber strain sensor.
///
/// Logs go to stderr; data (JSON lines, tables) goes to stdout.
#[derive(Debug, Parser)]
#[command(name = "clf-rig", version, about, long_about = None)]
pub struct Cli {
    /// More log output (repeat for more: -v debug, -vv trace). RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Less log output (-q warnings only, -qq errors only).
    #[arg(short = 'q', long = "log-quiet", action = clap::ArgAction::Count, global = true)]
    pub log_quiet: u8,
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// `-v` count minus `-q` count, for [`crate::logging::init`].
    pub fn verbosity(&self) -> i8 {
        let v = i8::try_from(self.verbose).unwrap_or(i8::MAX);
        let q = i8::try_from(self.log_quiet).unwrap_or(i8::MAX);
        v.saturating_sub(q)
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the experiment protocol on the rig and record every stream to one MCAP per test id.
    Record(RecordArgs),
    /// Run the virtual rig in real time: simulated ODiSI, XM430 and DFG55 until Ctrl-C.
    Sim(SimArgs),
    /// Rewrite a truncated recording into a valid one with everything that was complete.
    Recover(RecoverArgs),
    /// Build a fixed-rate dataset (CSV or Parquet) from recordings.
    Dataset(DatasetArgs),
    /// Live contact estimates from the ODiSI stream: one JSON line per estimate on stdout.
    Infer(InferArgs),
    /// Run the cascade over a recording as fast as it goes and print the paper's metrics.
    Replay(ReplayArgs),
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Rig configuration (TOML), e.g. examples/virtual-rig.toml.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Test ids to run (cv1..cv8, cc1..cc8): `--test cv1 --test cc5` or, as
    /// `python -m clf_rig`, `--test-ids cv1 cc5`.
    #[arg(
        long = "test",
        visible_alias = "test-ids",
        value_name = "ID",
        num_args = 1..,
        required_unless_present = "all"
    )]
    pub tests: Vec<String>,
    /// Run all 16 test ids, cv1..cv8 then cc1..cc8.
    #[arg(long, conflicts_with = "tests")]
    pub all: bool,
    /// Output folder (default: the configuration's output.dir).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// ODiSI endpoint HOST:PORT, overriding the configuration.
    #[arg(long, value_name = "HOST:PORT")]
    pub odisi: Option<String>,
    /// Motor serial port (U2D2 or pty), overriding the configuration.
    #[arg(long, value_name = "PATH")]
    pub motor: Option<String>,
    /// Gauge serial port, overriding the configuration.
    #[arg(long, value_name = "PATH")]
    pub gauge: Option<String>,
    /// Control port of a `clf-rig sim` started by hand (HOST:PORT, printed in its endpoints
    /// line): moves the obstacle between test ids and records its truth.
    #[arg(long, value_name = "HOST:PORT")]
    pub sim_control: Option<String>,
    /// The control token of that `clf-rig sim` (`token` in its endpoints line). Record holds
    /// the rig with it: no other client can move the obstacle while it runs.
    #[arg(
        long,
        value_name = "TOKEN",
        env = "CLF_RIG_SIM_TOKEN",
        hide_env_values = true
    )]
    pub sim_token: Option<String>,
    /// No progress display; one summary line per test id on stdout (an interlock that ends a
    /// recording early is still said on stderr).
    #[arg(long)]
    pub quiet: bool,
    /// Overwrite recordings that already exist in the output folder.
    #[arg(long)]
    pub force: bool,
    /// Home and tare even when the start-up checks find the rig loaded or the servo moving
    /// (logged, and noted in each file's metadata).
    #[arg(long)]
    pub override_startup_checks: bool,
    /// Estimate live while recording, with this model bundle, from the same interrogator
    /// client (newest frame) and the recorder's own motor readings: every estimate goes into
    /// the file being written as /clf/estimate.
    #[arg(long, value_name = "MODEL")]
    pub infer: Option<PathBuf>,
    /// With --infer: also write one JSON line per estimate to this file (a FIFO works).
    #[arg(long, value_name = "FILE", requires = "infer")]
    pub estimates: Option<PathBuf>,
    /// With --infer: rehearse the cascade this long before each frame is due (the stream's
    /// median interval after the last frame), so that a contact frame finds the model in the
    /// caches; 0 never rehearses. Each rehearsal costs about one contact frame's CPU time.
    #[arg(
        long,
        value_name = "MICROSECONDS",
        default_value_t = 1500,
        requires = "infer"
    )]
    pub warm_up_us: u64,
    /// --ros2 publishes the estimates of --infer on the ROS 2 graph (as `infer --ros2`);
    /// --ros2-streams adds every device reading the recorder logs.
    #[command(flatten)]
    pub ros2: Ros2Args,
    /// Every stream of the recording live (with --infer also the estimates, the shape and its
    /// 3D scene); see infer's --live.
    #[command(flatten)]
    pub live: crate::live_view::LiveArgs,
    /// Present Position (ticks) of the rig's home, 0 mm of tendon travel (as `infer
    /// --home-ticks`; valid while the servo stays powered). The start-up checks then refuse a
    /// servo outside the travel limits or away from the start position. Default: home is where
    /// the servo stands.
    #[arg(long, value_name = "TICKS", allow_hyphen_values = true)]
    pub home_ticks: Option<i64>,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Rig configuration (TOML); its [virtual_rig] section sets seed and strain rate.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Seed of every random process (overrides the configuration).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Test id placing the obstacle at start (cv1..cv8, cc1..cc8).
    #[arg(long = "test", value_name = "ID", default_value = "cv1")]
    pub test: String,
    /// TCP port of the simulated interrogator on 127.0.0.1 (0 = any free port).
    #[arg(long, default_value_t = 0)]
    pub odisi_port: u16,
    /// TCP port of the JSON-lines control channel on 127.0.0.1 (0 = any free port).
    #[arg(long, default_value_t = 0)]
    pub control_port: u16,
    /// Strain frame rate, Hz (overrides the configuration).
    #[arg(long)]
    pub strain_rate_hz: Option<f64>,
    /// Serve the virtual rig's truth and markers live (Foxglove WebSocket); see infer's --live.
    #[command(flatten)]
    pub live: crate::live_view::LiveArgs,
}

#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// The truncated recording.
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Where to write the recovered recording (default: FILE with `.recovered.mcap`).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Where the contact location label comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LabelSource {
    /// The virtual rig's `/sim/truth`.
    Truth,
    /// Backbone reconstruction from motion-capture markers.
    Mocap,
}

#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Recordings to sample.
    #[arg(value_name = "RECORDINGS", required = true)]
    pub recordings: Vec<PathBuf>,
    /// Output table: `.csv` or `.parquet`.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Sample rate, Hz (as `python -m clf_rig dataset --rate-hz`).
    #[arg(
        long = "rate-hz",
        visible_alias = "rate",
        default_value_t = 20.0,
        value_name = "HZ"
    )]
    pub rate: f64,
    /// Source of the contact location label.
    #[arg(long, value_enum, default_value_t = LabelSource::Truth)]
    pub labels: LabelSource,
    /// Force at and above which a sample is labelled contact, N.
    #[arg(long, default_value_t = 0.01)]
    pub contact_threshold: f64,
}

#[derive(Debug, Args)]
pub struct InferArgs {
    /// Model bundle folder (bundle.json, gb.json, cnn_film.onnx, golden.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Rig configuration (TOML), as `record` and `sim` read it: the interrogator's address,
    /// channel and CRC mode, the servo's id, baud, lead and direction, and the connect timeout.
    /// The flags below override it; without it the built-in configuration applies.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// ODiSI (or `clf-rig sim`) endpoint, HOST:PORT (port 50000 if omitted; default
    /// odisi.address).
    #[arg(long, value_name = "HOST:PORT")]
    pub odisi: Option<String>,
    /// ODiSI channel carrying the robot's fiber (default odisi.channel).
    #[arg(long, value_name = "N")]
    pub channel: Option<u8>,
    /// XM430 serial port (U2D2 or pty), read-only: position reads, never a command.
    #[arg(long, value_name = "PATH", conflicts_with = "motor_mm")]
    pub motor: Option<String>,
    /// Bus baud rate of the servo (default motor.baud).
    #[arg(long, value_name = "B")]
    pub baud: Option<u32>,
    /// Servo id (default motor.id).
    #[arg(long, value_name = "I")]
    pub id: Option<u8>,
    /// Ball-screw lead, mm of tendon travel per output revolution (default
    /// motor.lead_mm_per_rev).
    #[arg(long, value_name = "MM")]
    pub lead: Option<f64>,
    /// Positive ticks release the tendon (reversed screw; default motor.direction).
    #[arg(long)]
    pub reverse: bool,
    /// Present Position (ticks) of the rig's home, i.e. 0 mm of tendon travel.
    #[arg(
        long,
        value_name = "TICKS",
        conflicts_with = "home_here",
        requires = "motor",
        allow_negative_numbers = true
    )]
    pub home_ticks: Option<i64>,
    /// Take the servo's present position as 0 mm.
    #[arg(long, requires = "motor")]
    pub home_here: bool,
    /// Motor position poll rate, Hz.
    #[arg(long, default_value_t = 100.0, value_name = "HZ")]
    pub motor_poll_hz: f64,
    /// No motor: use this tendon position, mm, for every frame (estimates flagged `assumed`).
    #[arg(long, value_name = "MM", allow_negative_numbers = true)]
    pub motor_mm: Option<f64>,
    /// The virtual rig's control channel (`control` in `clf-rig sim`'s endpoints line): adds
    /// the rig's truth to each line and truth metrics to the summary, and, without `--motor`
    /// and `--motor-mm`, takes the tendon position from the rig's travel (flagged `last_known`).
    #[arg(long, value_name = "HOST:PORT")]
    pub sim_control: Option<String>,
    /// The control token of that `clf-rig sim` (`token` in its endpoints line).
    #[arg(
        long,
        value_name = "TOKEN",
        env = "CLF_RIG_SIM_TOKEN",
        hide_env_values = true
    )]
    pub sim_token: Option<String>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// At most this many estimates per second (frames in between are skipped and counted).
    #[arg(long = "rate-hz", visible_alias = "rate", value_name = "HZ")]
    pub rate: Option<f64>,
    /// Also record the strain frames used and the estimates to this MCAP file.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    /// Give up when no frame arrives on the channel within this many seconds (default
    /// odisi.connect_timeout_s).
    #[arg(long, value_name = "SECONDS")]
    pub connect_timeout: Option<f64>,
    /// Wait this long for metadata (gauge pitch) before estimating without the pitch check.
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS")]
    pub metadata_timeout: f64,
    #[command(flatten)]
    pub ros2: Ros2Args,
    #[command(flatten)]
    pub live: crate::live_view::LiveArgs,
}

/// The ROS 2 options of `infer` and `record --infer`.
#[derive(Debug, Clone, Default, Args)]
pub struct Ros2Args {
    /// Publish on the ROS 2 graph: each estimate as /clf/estimate (clf_msgs/msg/ContactEstimate),
    /// reliable, keep last 10. The domain is ROS_DOMAIN_ID; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    /// (or ROS_LOCALHOST_ONLY=1) keeps it on this machine.
    #[arg(long)]
    pub ros2: bool,
    /// With --ros2, also publish the streams this command has, with the sensor-data QoS (best
    /// effort, keep last 5): record publishes every device reading it logs (/odisi/strain,
    /// /actuator/state, /gauge/force; with or without --infer); infer publishes the strain
    /// frames it estimates on (/odisi/strain) and the shape from strain (/clf/shape).
    #[arg(long, requires = "ros2")]
    pub ros2_streams: bool,
}

/// Where the labels of `replay` come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// Contact and force from `/gauge/force` (force ≥ threshold), location from `--location`.
    Gauge,
    /// Contact, force and location from the virtual rig's `/sim/truth`.
    Truth,
}

/// Where the contact location label of `--labels gauge` comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Location {
    /// `/sim/truth` `location_mm` (virtual rig).
    Truth,
    /// Backbone reconstruction from `/mocap/markers` (mocap crate, default rig geometry and
    /// probe calibration, as `clf-rig dataset --labels mocap`).
    Mocap,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording.
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// Model bundle folder (bundle.json, gb.json, cnn_film.onnx, golden.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Label source.
    #[arg(long, value_enum, default_value_t = Labels::Gauge)]
    pub labels: Labels,
    /// Location label source for `--labels gauge` (default: /sim/truth when the file has it,
    /// else the motion-capture markers).
    #[arg(long, value_enum)]
    pub location: Option<Location>,
    /// Replay only the first N strain frames (a quick check of a long recording).
    #[arg(long, value_name = "N")]
    pub max_frames: Option<usize>,
    /// ODiSI channel to replay (default: the only channel in the file, else 1).
    #[arg(long, value_name = "N")]
    pub channel: Option<u8>,
    /// Gauge force at and above which a frame is labelled contact, N (`--labels gauge`).
    #[arg(long, default_value_t = 0.01, value_name = "N")]
    pub contact_threshold: f64,
    /// Oldest label (force or truth) still paired with a frame, ms.
    #[arg(long, default_value_t = 250.0, value_name = "MS")]
    pub max_label_age_ms: f64,
    #[command(flatten)]
    pub live: crate::live_view::LiveArgs,
    /// With --live: replay at X times the recorded pace (default 1, as recorded; 0 = as fast as
    /// the cascade runs).
    #[arg(long, value_name = "X", requires = "live")]
    pub speed: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn record_needs_a_test_or_all() {
        assert!(Cli::try_parse_from(["clf-rig", "record", "--config", "c.toml"]).is_err());
        assert!(
            Cli::try_parse_from([
                "clf-rig", "record", "--config", "c.toml", "--all", "--test", "cv1"
            ])
            .is_err()
        );
        let cli = Cli::try_parse_from([
            "clf-rig", "-vv", "record", "--config", "c.toml", "--test", "cv3",
        ])
        .unwrap();
        assert_eq!(cli.verbosity(), 2);
        match cli.command {
            Command::Record(a) => assert_eq!(a.tests, ["cv3"]),
            other => panic!("{other:?}"),
        }
        // The Python package's spelling of the same options.
        let cli = Cli::try_parse_from([
            "clf-rig",
            "record",
            "--config",
            "c.toml",
            "--test-ids",
            "cv3",
            "cc5",
        ])
        .unwrap();
        match cli.command {
            Command::Record(a) => assert_eq!(a.tests, ["cv3", "cc5"]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn dataset_defaults() {
        let cli = Cli::try_parse_from(["clf-rig", "dataset", "a.mcap", "--out", "d.csv"]).unwrap();
        for rate in ["--rate-hz", "--rate"] {
            let c = Cli::try_parse_from(["clf-rig", "dataset", "a.mcap", "--out", "d", rate, "10"])
                .unwrap();
            match c.command {
                Command::Dataset(a) => assert_eq!(a.rate, 10.0),
                other => panic!("{other:?}"),
            }
        }
        match cli.command {
            Command::Dataset(a) => {
                assert_eq!(a.rate, 20.0);
                assert_eq!(a.labels, LabelSource::Truth);
            }
            other => panic!("{other:?}"),
        }
    }
}
