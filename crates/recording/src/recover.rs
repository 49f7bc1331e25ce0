//! `clf-rig recover FILE`: rewrite a truncated or damaged recording into a valid one.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::{RecordingError, Result};
use crate::reader::RecordingReader;

/// What [`recover`] did.
#[derive(Debug)]
pub struct RecoverReport {
    pub input: PathBuf,
    pub output: PathBuf,
    /// Messages copied (every message of every complete chunk).
    pub messages: u64,
    pub per_topic: BTreeMap<String, u64>,
    pub metadata_records: usize,
    pub first_log_time_ns: Option<u64>,
    pub last_log_time_ns: Option<u64>,
    /// The input already had its footer: nothing was lost.
    pub input_was_complete: bool,
    /// Why the input could not be read further (`None` when it was read to the end).
    pub damage: Option<RecordingError>,
}

/// Default output name for recovering `input`: `name.recovered.mcap` beside it.
pub fn recovered_path(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    input.with_file_name(format!("{stem}.recovered.mcap"))
}

/// Copy every complete record of `input` into a new, finished recording at `output`: the
/// `clf_rig` and other metadata records, every schema and channel, and every message of every
/// chunk whose CRC checks, with their channel, sequence, log and publish times unchanged. The
/// output has a summary (statistics, chunk and message indexes) and a footer, so every MCAP
/// reader and `ros2 bag` open it. Damage in `input` is reported in
/// [`RecoverReport::damage`], not returned as an error; an error means nothing could be
/// salvaged or the output could not be written.
pub fn recover(input: impl AsRef<Path>, output: impl AsRef<Path>) -> Result<RecoverReport> {
    let input = input.as_ref();
    let output = output.as_ref();
    let mut reader = RecordingReader::open(input)?;
    let file = File::create(output).map_err(|e| RecordingError::io(output, e))?;
    let options = mcap::WriteOptions::new()
        .profile(crate::writer::PROFILE)
        .library(format!(
            "clf-rig recording {} (recovered)",
            env!("CARGO_PKG_VERSION")
        ))
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(4 * 1024 * 1024));
    let mut writer = options
        .create(BufWriter::with_capacity(1 << 20, file))
        .map_err(|e| RecordingError::mcap(output, e))?;

    let mut channel_map: HashMap<u16, u16> = HashMap::new();
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    let mut metadata_written = 0usize;
    let mut first = None;
    let mut last: Option<u64> = None;
    let mut copied = 0u64;

    let result = reader.for_each_message(|m| {
        let id = match channel_map.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema_id = if m.channel.schema_id == 0 {
                    0
                } else {
                    writer
                        .add_schema(
                            &m.channel.schema_name,
                            &m.channel.schema_encoding,
                            &m.channel.schema_data,
                        )
                        .map_err(|e| RecordingError::mcap(output, e))?
                };
                let id = writer
                    .add_channel(
                        schema_id,
                        &m.channel.topic_name,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(|e| RecordingError::mcap(output, e))?;
                channel_map.insert(m.channel.id, id);
                id
            }
        };
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: m.sequence,
                    log_time: m.log_time_ns,
                    publish_time: m.publish_time_ns,
                },
                m.data,
            )
            .map_err(|e| RecordingError::mcap(output, e))?;
        copied += 1;
        *per_topic.entry(m.channel.topic_name.clone()).or_default() += 1;
        // The earliest, not the first in file order (chunks need not be in time order).
        first = Some(first.map_or(m.log_time_ns, |f: u64| f.min(m.log_time_ns)));
        last = Some(last.map_or(m.log_time_ns, |l| l.max(m.log_time_ns)));
        Ok(())
    });

    // Metadata records sit between chunks; those before the damage are all known now.
    for m in reader.metadata() {
        writer
            .write_metadata(m)
            .map_err(|e| RecordingError::mcap(output, e))?;
        metadata_written += 1;
    }

    let (complete, damage) = match result {
        Ok(end) => (end.complete, None),
        // A failure to write the output is an error of recover itself.
        Err(e @ (RecordingError::Mcap { .. } | RecordingError::Io { .. })) => return Err(e),
        Err(e) => (false, Some(e)),
    };
    if copied == 0 && metadata_written == 0 && damage.is_some() {
        drop(writer);
        let _ = std::fs::remove_file(output);
        return Err(RecordingError::NothingRecoverable {
            path: input.to_path_buf(),
        });
    }
    writer
        .finish()
        .map_err(|e| RecordingError::mcap(output, e))?;
    let mut sink = writer.into_inner();
    std::io::Write::flush(&mut sink).map_err(|e| RecordingError::io(output, e))?;

    Ok(RecoverReport {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        messages: copied,
        per_topic,
        metadata_records: metadata_written,
        first_log_time_ns: first,
        last_log_time_ns: last,
        input_was_complete: complete,
        damage,
    })
}
