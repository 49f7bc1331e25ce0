//! Crash-safe MCAP writer: profile `ros2`, `ros2msg` schemas, `cdr` payloads, zstd chunks.
//!
//! Crash safety: a chunk is closed and written out, and the file flushed to the operating
//! system, as soon as it spans [`WriterOptions::flush_interval_ns`] of log time (1 s by
//! default), checked on every write and by [`RecordingWriter::poll`], which the recording loop
//! calls on a timer so that an idle stream is flushed too. Chunks are assembled in memory and
//! written whole, so after a `kill -9` the file holds complete chunks followed at most by the
//! part of one chunk that was being written: [`crate::recover()`] turns that into a valid file
//! losing at most the last interval.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use crate::cdr::CdrWriter;
use crate::error::{RecordingError, Result};
use crate::msg::{RosMessage, Topic};

/// Profile, schema encoding and message encoding of every recording.
pub const PROFILE: &str = "ros2";
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";
/// Name of the file-level metadata record written by [`RecordingWriter::create`].
pub const METADATA_NAME: &str = "clf_rig";

/// QoS rosbag2 offers on playback: reliable, volatile, keep-last (as rosbag2 itself records
/// for a reliable publisher). Stored as the `offered_qos_profiles` channel metadata.
pub const OFFERED_QOS_PROFILES: &str = "- history: 3
  depth: 0
  reliability: 1
  durability: 2
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false
";

/// How a recording is written.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Close the open chunk once it spans this much log time (ns). Default 1 s.
    pub flush_interval_ns: u64,
    /// Close the open chunk once it holds this many uncompressed bytes. Default 4 MiB.
    pub chunk_size: u64,
    /// zstd level (0 = the library default, 3). Default 6: on strain data it saves 5-10 % over
    /// level 3 for about 1 % of a core more at 1 kHz (see the writer bench).
    pub zstd_level: u32,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            flush_interval_ns: 1_000_000_000,
            chunk_size: 4 * 1024 * 1024,
            zstd_level: 6,
        }
    }
}

/// Where the recording came from (file-level metadata; ARCHITECTURE.md, MCAP layout).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordingInfo {
    /// `true` for the virtual rig (rig-sim), `false` for hardware.
    pub virtual_rig: bool,
    /// Test id recorded (cv1..cv8, cc1..cc8), or empty for a free recording.
    pub test_id: String,
    /// clf-rig version that wrote the file.
    pub software_version: String,
    /// Rig configuration as JSON (devices, ports, gauge layout, calibration, limits).
    pub rig_config_json: String,
    /// Simulator parameters as JSON (virtual rig only, else empty).
    pub sim_params_json: String,
    /// Simulator seed (virtual rig only).
    pub sim_seed: Option<u64>,
    /// Anything else worth keeping with the file.
    pub extra: BTreeMap<String, String>,
}

impl RecordingInfo {
    /// The key/value map written as the `clf_rig` metadata record.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = self.extra.clone();
        m.insert(
            "rig".into(),
            if self.virtual_rig {
                "virtual"
            } else {
                "hardware"
            }
            .into(),
        );
        m.insert("test_id".into(), self.test_id.clone());
        m.insert("software_version".into(), self.software_version.clone());
        m.insert("rig_config".into(), self.rig_config_json.clone());
        if self.virtual_rig {
            m.insert("sim_params".into(), self.sim_params_json.clone());
            if let Some(seed) = self.sim_seed {
                m.insert("sim_seed".into(), seed.to_string());
            }
        }
        m
    }

    /// Read back from the `clf_rig` metadata record.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let known = [
            "rig",
            "test_id",
            "software_version",
            "rig_config",
            "sim_params",
            "sim_seed",
        ];
        let get = |k: &str| map.get(k).cloned().unwrap_or_default();
        Self {
            virtual_rig: map.get("rig").is_some_and(|r| r == "virtual"),
            test_id: get("test_id"),
            software_version: get("software_version"),
            rig_config_json: get("rig_config"),
            sim_params_json: get("sim_params"),
            sim_seed: map.get("sim_seed").and_then(|s| s.parse().ok()),
            extra: map
                .iter()
                .filter(|(k, _)| !known.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        }
    }
}

/// Counts returned by [`RecordingWriter::finish`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriteSummary {
    pub messages: u64,
    pub chunks: u32,
    pub bytes: u64,
    pub per_topic: BTreeMap<&'static str, u64>,
}

#[derive(Debug, Clone, Copy)]
struct ChannelState {
    id: u16,
    sequence: u32,
    count: u64,
}

/// Writes one recording. Call [`RecordingWriter::finish`] at the end to see its errors; a writer
/// dropped without it is finished by the `mcap` writer's own `Drop` (errors ignored), and a file
/// left by a crash is repaired by [`crate::recover()`].
pub struct RecordingWriter<W: Write + Seek = BufWriter<File>> {
    inner: mcap::Writer<W>,
    path: PathBuf,
    options: WriterOptions,
    channels: [Option<ChannelState>; Topic::ALL.len()],
    chunk_start_ns: Option<u64>,
    cdr: CdrWriter,
    chunks_closed: u32,
    last_odisi_metadata: Option<String>,
}

impl RecordingWriter<BufWriter<File>> {
    /// Create (truncate) `path` and write the header and the `clf_rig` metadata record.
    pub fn create(
        path: impl AsRef<Path>,
        info: &RecordingInfo,
        options: WriterOptions,
    ) -> Result<Self> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|e| RecordingError::io(path, e))?;
        Self::new(BufWriter::with_capacity(1 << 20, file), path, info, options)
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Write to any seekable sink; `path` is only used to name it in errors.
    pub fn new(
        sink: W,
        path: impl Into<PathBuf>,
        info: &RecordingInfo,
        options: WriterOptions,
    ) -> Result<Self> {
        let path = path.into();
        if options.flush_interval_ns == 0 {
            return Err(RecordingError::InvalidOption {
                option: "flush_interval_ns",
                value: "0".into(),
                reason: "must be positive",
            });
        }
        let mcap_options = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("clf-rig recording {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            // Compress on the calling thread: predictable CPU, no pool on a shared machine.
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size))
            // Assemble chunks in memory and write them whole (see the module docs).
            .disable_seeking(true);
        let mut inner = mcap_options
            .create(sink)
            .map_err(|e| RecordingError::mcap(&path, e))?;
        inner
            .write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.into(),
                metadata: info.to_map(),
            })
            .map_err(|e| RecordingError::mcap(&path, e))?;
        inner.flush().map_err(|e| RecordingError::mcap(&path, e))?;
        Ok(Self {
            inner,
            path,
            options,
            channels: [None; Topic::ALL.len()],
            chunk_start_ns: None,
            cdr: CdrWriter::with_capacity(2048),
            chunks_closed: 0,
            last_odisi_metadata: None,
        })
    }

    /// File this writer writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn channel(&mut self, topic: Topic) -> Result<usize> {
        let idx = Topic::ALL
            .iter()
            .position(|t| *t == topic)
            .unwrap_or_default();
        if self.channels.get(idx).copied().flatten().is_none() {
            let schema = topic.schema();
            let schema_id = self
                .inner
                .add_schema(topic.type_name(), SCHEMA_ENCODING, schema.as_bytes())
                .map_err(|e| RecordingError::mcap(&self.path, e))?;
            let metadata = BTreeMap::from([(
                "offered_qos_profiles".to_string(),
                OFFERED_QOS_PROFILES.to_string(),
            )]);
            let id = self
                .inner
                .add_channel(schema_id, topic.name(), MESSAGE_ENCODING, &metadata)
                .map_err(|e| RecordingError::mcap(&self.path, e))?;
            if let Some(slot) = self.channels.get_mut(idx) {
                *slot = Some(ChannelState {
                    id,
                    sequence: 0,
                    count: 0,
                });
            }
        }
        Ok(idx)
    }

    /// Write one message on its topic; its log time (and publish time) is its host time, its
    /// MCAP sequence the device counter where there is one (OMSP sequence number for strain).
    pub fn write<M: RosMessage>(&mut self, msg: &M) -> Result<()> {
        self.cdr.clear();
        msg.encode(&mut self.cdr);
        self.write_encoded(M::TOPIC, msg.log_time_ns(), msg.mcap_sequence())
    }

    /// Write any message on its topic.
    pub fn write_any(&mut self, msg: &crate::msg::AnyMessage) -> Result<()> {
        msg.encode_into(&mut self.cdr);
        let sequence = match msg {
            crate::msg::AnyMessage::Strain(f) => f.mcap_sequence(),
            _ => None,
        };
        self.write_encoded(msg.topic(), msg.log_time_ns(), sequence)
    }

    /// Same as [`RecordingWriter::write`] for a strain frame.
    pub fn write_strain(&mut self, frame: &crate::msg::StrainFrame) -> Result<()> {
        self.write(frame)
    }

    /// Write the OMSP metadata JSON on `/odisi/metadata` only when it differs from the last one
    /// written (the interrogator repeats it every few seconds). Returns whether it was written.
    pub fn write_odisi_metadata_if_changed(
        &mut self,
        host_time_ns: u64,
        json: &str,
    ) -> Result<bool> {
        if self.last_odisi_metadata.as_deref() == Some(json) {
            return Ok(false);
        }
        self.write(&crate::msg::OdisiMetadata {
            host_time_ns,
            json: json.to_string(),
        })?;
        self.last_odisi_metadata = Some(json.to_string());
        Ok(true)
    }

    /// Chunks closed by the flush interval or an explicit flush so far.
    pub fn chunks_closed(&self) -> u32 {
        self.chunks_closed
    }

    fn write_encoded(&mut self, topic: Topic, log_time: u64, sequence: Option<u32>) -> Result<()> {
        self.flush_if_due(log_time)?;
        let idx = self.channel(topic)?;
        let Some(Some(state)) = self.channels.get_mut(idx) else {
            return Ok(());
        };
        let header = mcap::records::MessageHeader {
            channel_id: state.id,
            sequence: sequence.unwrap_or(state.sequence),
            log_time,
            publish_time: log_time,
        };
        state.sequence = state.sequence.wrapping_add(1);
        state.count += 1;
        self.inner
            .write_to_known_channel(&header, self.cdr.as_bytes())
            .map_err(|e| RecordingError::mcap(&self.path, e))?;
        if self.chunk_start_ns.is_none() {
            self.chunk_start_ns = Some(log_time);
        }
        Ok(())
    }

    fn flush_if_due(&mut self, now_ns: u64) -> Result<()> {
        if let Some(start) = self.chunk_start_ns
            && now_ns.saturating_sub(start) >= self.options.flush_interval_ns
        {
            self.flush()?;
        }
        Ok(())
    }

    /// Close the open chunk if it has been open for the flush interval at host time `now_ns`.
    /// Call it on a timer (e.g. every 100 ms) so that a quiet recording is flushed too.
    pub fn poll(&mut self, now_ns: u64) -> Result<()> {
        self.flush_if_due(now_ns)
    }

    /// Close the open chunk and hand everything to the operating system now.
    pub fn flush(&mut self) -> Result<()> {
        self.inner
            .flush()
            .map_err(|e| RecordingError::mcap(&self.path, e))?;
        if self.chunk_start_ns.take().is_some() {
            self.chunks_closed += 1;
        }
        Ok(())
    }

    /// Add a metadata record (closes the open chunk first).
    pub fn write_metadata(&mut self, name: &str, map: BTreeMap<String, String>) -> Result<()> {
        self.inner
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: map,
            })
            .map_err(|e| RecordingError::mcap(&self.path, e))?;
        self.chunk_start_ns = None;
        Ok(())
    }

    /// Write the summary (statistics, schemas, channels, indexes) and footer.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let summary = self
            .inner
            .finish()
            .map_err(|e| RecordingError::mcap(&self.path, e))?;
        let stats = summary.stats.unwrap_or_default();
        let per_topic = Topic::ALL
            .iter()
            .zip(self.channels.iter())
            .filter_map(|(t, c)| c.map(|c| (t.name(), c.count)))
            .collect();
        let mut sink = self.inner.into_inner();
        sink.flush()
            .map_err(|e| RecordingError::io(&self.path, e))?;
        let bytes = sink
            .stream_position()
            .map_err(|e| RecordingError::io(&self.path, e))?;
        Ok(WriteSummary {
            messages: stats.message_count,
            chunks: stats.chunk_count,
            bytes,
            per_topic,
        })
    }
}
