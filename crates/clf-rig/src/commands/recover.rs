//! `clf-rig recover FILE [--out F]`: rewrite a truncated recording into a valid one with
//! everything that was complete (a thin wrapper over [`recording::recover`]).

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;

use crate::cli::RecoverArgs;
use crate::exit;

pub fn run(args: RecoverArgs) -> anyhow::Result<ExitCode> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| recording::recovered_path(&args.file));
    if out == args.file {
        return Err(exit::usage(anyhow::anyhow!(
            "--out {} would overwrite the input",
            out.display()
        )));
    }
    let report = recording::recover(&args.file, &out)
        .with_context(|| format!("recovering {}", args.file.display()))?;
    match &report.damage {
        None if report.input_was_complete => {
            tracing::info!("{} was complete; copied unchanged", args.file.display());
        }
        None => tracing::info!("{} read to its end", args.file.display()),
        Some(d) => tracing::warn!("{} is damaged: {d}", args.file.display()),
    }
    // The summary is data: one JSON line on stdout.
    let summary = serde_json::json!({
        "input": report.input,
        "output": report.output,
        "messages": report.messages,
        "per_topic": report.per_topic,
        "metadata_records": report.metadata_records,
        "first_log_time_ns": report.first_log_time_ns,
        "last_log_time_ns": report.last_log_time_ns,
        "input_was_complete": report.input_was_complete,
        "damage": report.damage.as_ref().map(ToString::to_string),
    });
    writeln!(std::io::stdout(), "{summary}")?;
    Ok(exit::code(exit::OK))
}
