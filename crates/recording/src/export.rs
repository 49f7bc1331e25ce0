//! Dataset tables for people who want a table: CSV and Parquet (`clf-rig dataset`).
//!
//! One row per sample. Columns, in order: `recording` (index into the source list), `source`
//! (file name), `time_ns`, `time_s`, `test_id`, `repetition`, `motor_mm`, `force_n`, `contact`,
//! `location_mm`, `strain_0` .. `strain_{N-1}` (µε), and, when targets are given,
//! `target_0` .. `target_{R-1}` (the Gaussian force targets, N, as
//! `clf_infer::targets::dataset_targets` computes them). NaN is written as `NaN` in CSV
//! and as a floating-point NaN in Parquet (every column is required, none is null).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Arc;

use parquet::basic::{Compression, ZstdLevel};
use parquet::data_type::{
    BoolType, ByteArray, ByteArrayType, DoubleType, FloatType, Int32Type, Int64Type,
};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

use crate::dataset::Dataset;
use crate::error::{RecordingError, Result};

/// Force targets to add as columns: `regions` values per sample, row-major (`[len, regions]`).
#[derive(Debug, Clone, Copy)]
pub struct TargetColumns<'a> {
    pub regions: usize,
    pub values: &'a [f32],
}

/// The targets as `(regions, values)`, refused unless there is one row per sample.
fn target_rows<'a>(
    ds: &Dataset,
    targets: Option<TargetColumns<'a>>,
) -> Result<Option<(usize, &'a [f32])>> {
    let Some(t) = targets else {
        return Ok(None);
    };
    if t.regions == 0 || t.values.len() != ds.len() * t.regions {
        return Err(RecordingError::RaggedDataset {
            column: "target",
            rows: ds.len() * t.regions,
            len: t.values.len(),
        });
    }
    Ok(Some((t.regions, t.values)))
}

fn source_names(ds: &Dataset) -> Vec<String> {
    ds.sources
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Write `ds` as CSV (header line, then one line per sample).
pub fn write_csv(
    ds: &Dataset,
    path: impl AsRef<Path>,
    targets: Option<TargetColumns<'_>>,
) -> Result<()> {
    let path = path.as_ref();
    ds.check()?;
    let io = |e| RecordingError::io(path, e);
    let mut w = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
    let names = source_names(ds);
    let mut header = String::from(
        "recording,source,time_ns,time_s,test_id,repetition,motor_mm,force_n,contact,location_mm",
    );
    for k in 0..ds.gauge_count {
        header.push_str(&format!(",strain_{k}"));
    }
    let tau = target_rows(ds, targets)?;
    if let Some((r, _)) = &tau {
        for j in 0..*r {
            header.push_str(&format!(",target_{j}"));
        }
    }
    writeln!(w, "{header}").map_err(io)?;
    let mut line = String::with_capacity(8 * (ds.gauge_count + 80));
    for i in 0..ds.len() {
        use std::fmt::Write as _;
        line.clear();
        let rec = ds.recording.get(i).copied().unwrap_or_default();
        let source = names
            .get(rec as usize)
            .map(String::as_str)
            .unwrap_or_default();
        // Writing into a String cannot fail.
        let _ = write!(
            line,
            "{rec},{},{},{},{},{},{},{},{},{}",
            csv_field(source),
            ds.time_ns.get(i).copied().unwrap_or_default(),
            ds.time_s.get(i).copied().unwrap_or_default(),
            csv_field(ds.test_id.get(i).map(String::as_str).unwrap_or_default()),
            ds.repetition.get(i).copied().unwrap_or_default(),
            ds.motor_mm.get(i).copied().unwrap_or(f64::NAN),
            ds.force_n.get(i).copied().unwrap_or(f64::NAN),
            u8::from(ds.contact.get(i).copied().unwrap_or_default()),
            ds.location_mm.get(i).copied().unwrap_or(f64::NAN),
        );
        for v in ds.strain_row(i).unwrap_or_default() {
            let _ = write!(line, ",{v}");
        }
        if let Some((r, t)) = &tau {
            for v in t.get(i * r..(i + 1) * r).unwrap_or_default() {
                let _ = write!(line, ",{v}");
            }
        }
        line.push('\n');
        w.write_all(line.as_bytes()).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Rows per Parquet row group.
const ROW_GROUP: usize = 65_536;

/// Write `ds` as a Parquet file (zstd pages, one row group per 65 536 samples).
pub fn write_parquet(
    ds: &Dataset,
    path: impl AsRef<Path>,
    targets: Option<TargetColumns<'_>>,
) -> Result<()> {
    let path = path.as_ref();
    ds.check()?;
    let pq = |source| RecordingError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    let mut schema = String::from(
        "message clf_rig_dataset {
  required int32 recording;
  required binary source (UTF8);
  required int64 time_ns;
  required double time_s;
  required binary test_id (UTF8);
  required int32 repetition;
  required double motor_mm;
  required double force_n;
  required boolean contact;
  required double location_mm;
",
    );
    for k in 0..ds.gauge_count {
        schema.push_str(&format!("  required float strain_{k};\n"));
    }
    let tau = target_rows(ds, targets)?;
    if let Some((r, _)) = &tau {
        for j in 0..*r {
            schema.push_str(&format!("  required float target_{j};\n"));
        }
    }
    schema.push('}');
    let schema: Arc<Type> =
        Arc::new(parquet::schema::parser::parse_message_type(&schema).map_err(pq)?);
    let props = Arc::new(
        WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_created_by(format!("clf-rig recording {}", env!("CARGO_PKG_VERSION")))
            .build(),
    );
    let file = File::create(path).map_err(|e| RecordingError::io(path, e))?;
    let mut writer = SerializedFileWriter::new(BufWriter::new(file), schema, props).map_err(pq)?;
    let names = source_names(ds);
    let n = ds.len();
    let g = ds.gauge_count;
    let mut start = 0;
    let mut column_f32 = Vec::with_capacity(ROW_GROUP);
    while start < n {
        let end = (start + ROW_GROUP).min(n);
        let rows = start..end;
        let mut rg = writer.next_row_group().map_err(pq)?;
        let mut col = 0usize;
        while let Some(mut c) = rg.next_column().map_err(pq)? {
            match col {
                0 => {
                    let v: Vec<i32> = ds.recording[rows.clone()]
                        .iter()
                        .map(|r| *r as i32)
                        .collect();
                    c.typed::<Int32Type>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                1 => {
                    let v: Vec<ByteArray> = ds.recording[rows.clone()]
                        .iter()
                        .map(|r| {
                            ByteArray::from(
                                names
                                    .get(*r as usize)
                                    .map(String::as_str)
                                    .unwrap_or_default(),
                            )
                        })
                        .collect();
                    c.typed::<ByteArrayType>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                2 => {
                    let v: Vec<i64> = ds.time_ns[rows.clone()]
                        .iter()
                        .map(|t| i64::try_from(*t).unwrap_or(i64::MAX))
                        .collect();
                    c.typed::<Int64Type>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                3 => {
                    c.typed::<DoubleType>()
                        .write_batch(&ds.time_s[rows.clone()], None, None)
                        .map_err(pq)?;
                }
                4 => {
                    let v: Vec<ByteArray> = ds.test_id[rows.clone()]
                        .iter()
                        .map(|s| ByteArray::from(s.as_str()))
                        .collect();
                    c.typed::<ByteArrayType>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                5 => {
                    let v: Vec<i32> = ds.repetition[rows.clone()]
                        .iter()
                        .map(|r| i32::from(*r))
                        .collect();
                    c.typed::<Int32Type>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                6 => {
                    c.typed::<DoubleType>()
                        .write_batch(&ds.motor_mm[rows.clone()], None, None)
                        .map_err(pq)?;
                }
                7 => {
                    c.typed::<DoubleType>()
                        .write_batch(&ds.force_n[rows.clone()], None, None)
                        .map_err(pq)?;
                }
                8 => {
                    c.typed::<BoolType>()
                        .write_batch(&ds.contact[rows.clone()], None, None)
                        .map_err(pq)?;
                }
                9 => {
                    c.typed::<DoubleType>()
                        .write_batch(&ds.location_mm[rows.clone()], None, None)
                        .map_err(pq)?;
                }
                k if k < 10 + g => {
                    let gauge = k - 10;
                    column_f32.clear();
                    column_f32.extend(
                        rows.clone()
                            .map(|i| ds.strain.get(i * g + gauge).copied().unwrap_or(f32::NAN)),
                    );
                    c.typed::<FloatType>()
                        .write_batch(&column_f32, None, None)
                        .map_err(pq)?;
                }
                k => {
                    let j = k - 10 - g;
                    column_f32.clear();
                    if let Some((r, t)) = &tau {
                        column_f32.extend(
                            rows.clone()
                                .map(|i| t.get(i * r + j).copied().unwrap_or(f32::NAN)),
                        );
                    }
                    c.typed::<FloatType>()
                        .write_batch(&column_f32, None, None)
                        .map_err(pq)?;
                }
            }
            c.close().map_err(pq)?;
            col += 1;
        }
        rg.close().map_err(pq)?;
        start = end;
    }
    writer.close().map_err(pq)?;
    Ok(())
}
