//! Vicon Nexus "Trajectories" CSV: writer (from [`MarkerFrame`]s) and parser.
//!
//! Accepted layout (what Nexus writes when exporting trajectories to CSV):
//!
//! ```text
//! Trajectories                                   <- section name (lines before it are skipped)
//! 100                                            <- capture rate, Hz
//! ,,clf_rig:base_1,,,clf_rig:base_2,,,...        <- marker names, one every 3 columns
//! Frame,Sub Frame,X,Y,Z,X,Y,Z,...                <- column names
//! ,,mm,mm,mm,mm,mm,mm,...                        <- units: only mm is accepted
//! 1,0,-61.2,30.1,20.0,...                        <- one row per frame
//!                                                <- a blank line (or EOF) ends the section
//! ```
//!
//! - Marker names may carry a `Subject:` prefix; everything up to the last `:` is dropped, so
//!   `clf_rig:cm_3` and `CM:cm_3` both become `cm_3`. Two columns ending in the same name are an
//!   error. Names the reconstruction does not use (other subjects, unlabelled `*12`) are kept
//!   in the frames and ignored later.
//! - An occluded marker has its three cells empty; partly empty triples are an error. Rows may
//!   omit trailing empty cells (treated as occluded); rows longer than the header are an error.
//! - Column names must be `X`, `Y`, `Z` per marker (case-insensitive); units must be `mm`.
//! - `Frame` is the motion-capture frame number. Nexus has no host clock, so the host time of
//!   each frame is `start_time_ns + (frame − first frame) / rate`; pass the synchronised start.
//! - Content after the blank line that ends the section (e.g. `Model Outputs`) is ignored.

use std::io::Write;

use crate::error::MocapError;
use crate::frame::{Marker, MarkerFrame};

/// Frames read from a Nexus CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct NexusTrajectories {
    /// Capture rate from the header, Hz.
    pub rate_hz: f64,
    /// Marker names in column order (without subject prefix).
    pub marker_names: Vec<String>,
    /// One frame per data row.
    pub frames: Vec<MarkerFrame>,
}

/// Write `frames` as a Nexus Trajectories CSV. Columns are the union of marker names in order of
/// first appearance, each prefixed with `subject:`; occluded or non-finite markers, and markers
/// absent from a frame, are written as empty cells.
pub fn write_nexus_csv<W: Write>(
    mut out: W,
    frames: &[MarkerFrame],
    subject: &str,
    rate_hz: f64,
) -> Result<(), MocapError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(MocapError::InvalidConfig {
            field: "rate_hz",
            value: rate_hz,
            reason: "must be finite and positive",
        });
    }
    let mut names: Vec<&str> = Vec::new();
    for f in frames {
        for m in &f.markers {
            if !names.contains(&m.name.as_str()) {
                names.push(&m.name);
            }
        }
    }
    writeln!(out, "Trajectories")?;
    writeln!(out, "{rate_hz}")?;
    let mut line = String::from(",");
    for n in &names {
        line.push_str(&format!(",{subject}:{n},,"));
    }
    writeln!(out, "{line}")?;
    writeln!(out, "Frame,Sub Frame{}", ",X,Y,Z".repeat(names.len()))?;
    writeln!(out, ",{}", ",mm,mm,mm".repeat(names.len()))?;
    for f in frames {
        let mut row = format!("{},0", f.frame);
        for n in &names {
            match f.get(n) {
                Some(m) if !m.occluded && m.position_mm.iter().all(|v| v.is_finite()) => {
                    let p = m.position_mm;
                    row.push_str(&format!(",{},{},{}", p[0], p[1], p[2]));
                }
                _ => row.push_str(",,,"),
            }
        }
        writeln!(out, "{row}")?;
    }
    writeln!(out)?;
    Ok(())
}

fn cells(line: &str) -> Vec<&str> {
    line.trim_end_matches(['\r', '\n'])
        .split(',')
        .map(str::trim)
        .collect()
}

/// Parse a Nexus Trajectories CSV (see the module docs for the accepted columns).
pub fn parse_nexus_csv(text: &str, start_time_ns: u64) -> Result<NexusTrajectories, MocapError> {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .position(|l| {
            cells(l.trim_start_matches('\u{feff}'))
                .first()
                .is_some_and(|c| c.eq_ignore_ascii_case("Trajectories"))
        })
        .ok_or(MocapError::CsvNoTrajectories { lines: lines.len() })?;
    let header = |k: usize, reason: &'static str| -> Result<&str, MocapError> {
        lines.get(start + k).copied().ok_or(MocapError::CsvHeader {
            line: start + k + 1,
            reason,
            found: String::new(),
        })
    };
    // line numbers below are 1-based for messages
    let rate_line = header(1, "missing capture-rate line")?;
    let rate_cell = cells(rate_line).first().copied().unwrap_or("").to_owned();
    let rate_hz: f64 = rate_cell.parse().map_err(|_| MocapError::CsvHeader {
        line: start + 2,
        reason: "capture rate is not a number",
        found: rate_cell.clone(),
    })?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(MocapError::CsvHeader {
            line: start + 2,
            reason: "capture rate must be positive",
            found: rate_cell,
        });
    }

    let names_cells = cells(header(2, "missing marker-name line")?);
    let mut marker_names: Vec<String> = Vec::new();
    let mut k = 2;
    while k < names_cells.len() {
        let raw = names_cells[k];
        if raw.is_empty() {
            if names_cells[k..].iter().all(|c| c.is_empty()) {
                break;
            }
            return Err(MocapError::CsvHeader {
                line: start + 3,
                reason: "marker names must start every third column from column 3",
                found: names_cells.join(","),
            });
        }
        let name = raw.rsplit(':').next().unwrap_or(raw).to_owned();
        if marker_names.contains(&name) {
            return Err(MocapError::DuplicateMarker { name, count: 2 });
        }
        for extra in names_cells.iter().skip(k + 1).take(2) {
            if !extra.is_empty() {
                return Err(MocapError::CsvHeader {
                    line: start + 3,
                    reason: "marker names must start every third column from column 3",
                    found: names_cells.join(","),
                });
            }
        }
        marker_names.push(name);
        k += 3;
    }
    if marker_names.is_empty() {
        return Err(MocapError::CsvHeader {
            line: start + 3,
            reason: "no marker names",
            found: names_cells.join(","),
        });
    }
    let ncols = 2 + 3 * marker_names.len();

    let col_line = header(3, "missing column-name line")?;
    let cols = cells(col_line);
    let axes = ["X", "Y", "Z"];
    let cols_ok = cols.len() >= ncols
        && cols[0].eq_ignore_ascii_case("Frame")
        && cols[1].eq_ignore_ascii_case("Sub Frame")
        && (0..3 * marker_names.len()).all(|i| cols[2 + i].eq_ignore_ascii_case(axes[i % 3]));
    if !cols_ok {
        return Err(MocapError::CsvHeader {
            line: start + 4,
            reason: "expected 'Frame,Sub Frame' then X,Y,Z for every marker",
            found: col_line.to_owned(),
        });
    }
    let unit_cells = cells(header(4, "missing unit line")?);
    for i in 2..ncols {
        let u = unit_cells.get(i).copied().unwrap_or("");
        if u != "mm" {
            return Err(MocapError::CsvUnit {
                line: start + 5,
                column: i + 1,
                unit: u.to_owned(),
            });
        }
    }

    let mut frames = Vec::new();
    let mut first_frame: Option<u64> = None;
    for (idx, raw) in lines.iter().enumerate().skip(start + 5) {
        let line_no = idx + 1;
        if raw.trim().is_empty() {
            break;
        }
        let c = cells(raw);
        if c.len() > ncols {
            return Err(MocapError::CsvRowLength {
                line: line_no,
                expected: ncols,
                found: c.len(),
            });
        }
        let cell = |i: usize| c.get(i).copied().unwrap_or("");
        let frame: u64 = cell(0).parse().map_err(|_| MocapError::CsvField {
            line: line_no,
            column: 1,
            text: cell(0).to_owned(),
        })?;
        let _sub: u64 = cell(1).parse().map_err(|_| MocapError::CsvField {
            line: line_no,
            column: 2,
            text: cell(1).to_owned(),
        })?;
        let first = *first_frame.get_or_insert(frame);
        let mut markers = Vec::with_capacity(marker_names.len());
        for (j, name) in marker_names.iter().enumerate() {
            let base = 2 + 3 * j;
            let triple = [cell(base), cell(base + 1), cell(base + 2)];
            let empty = triple.iter().filter(|t| t.is_empty()).count();
            if empty == 3 {
                markers.push(Marker::occluded(name.clone()));
                continue;
            }
            if empty > 0 {
                return Err(MocapError::CsvPartialMarker {
                    line: line_no,
                    marker: name.clone(),
                    empty,
                });
            }
            let mut p = [0.0; 3];
            for (a, t) in triple.iter().enumerate() {
                p[a] = t.parse().map_err(|_| MocapError::CsvField {
                    line: line_no,
                    column: base + a + 1,
                    text: (*t).to_owned(),
                })?;
            }
            markers.push(Marker::new(name.clone(), p));
        }
        let dt = frame.saturating_sub(first) as f64 / rate_hz;
        frames.push(MarkerFrame {
            frame,
            host_time_ns: start_time_ns.saturating_add((dt * 1e9).round() as u64),
            markers,
        });
    }
    Ok(NexusTrajectories {
        rate_hz,
        marker_names,
        frames,
    })
}
