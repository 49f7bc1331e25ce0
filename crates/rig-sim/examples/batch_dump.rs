//! Dump batch-mode protocol runs as JSON lines, one frame per line.
//!
//! ```text
//! cargo run -p rig-sim --release --example batch_dump -- [--seed N] [--tests cv1,cc3|all]
//!     [--params params.json] [--ideal] [--markers] [--out frames.jsonl]
//! ```
//! `--params` is a JSON file of [`rig_sim::RigParams`] (missing fields take their defaults);
//! `--set a.b=value` overrides one parameter (repeatable), e.g. `--set odisi.white_ue=5`.
use std::io::{BufWriter, Write};

use rig_sim::{BatchOptions, Rig, RigParams, TestId, run_test};

fn set_param(params: &mut serde_json::Value, assignment: &str) -> Result<(), String> {
    let (path, value) = assignment
        .split_once('=')
        .ok_or_else(|| format!("--set needs key=value, got `{assignment}`"))?;
    let value: serde_json::Value =
        serde_json::from_str(value).unwrap_or_else(|_| serde_json::Value::String(value.to_owned()));
    let mut node = params;
    let keys: Vec<&str> = path.split('.').collect();
    for (i, k) in keys.iter().enumerate() {
        let obj = node
            .as_object_mut()
            .ok_or_else(|| format!("`{path}`: `{k}` is not inside an object"))?;
        if i + 1 == keys.len() {
            if !obj.contains_key(*k) {
                return Err(format!("unknown parameter `{path}`"));
            }
            obj.insert((*k).to_owned(), value);
            return Ok(());
        }
        node = obj
            .get_mut(*k)
            .ok_or_else(|| format!("unknown parameter group `{k}` in `{path}`"))?;
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut seed = 1u64;
    let mut tests = TestId::all();
    let mut params = RigParams::default();
    let mut sets = Vec::new();
    let mut opts = BatchOptions::default();
    let mut out: Box<dyn Write> = Box::new(std::io::stdout().lock());
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seed" => seed = args.next().ok_or("--seed needs a value")?.parse()?,
            "--tests" => {
                let v = args.next().ok_or("--tests needs a value")?;
                if v != "all" {
                    tests = v.split(',').map(str::parse).collect::<Result<_, _>>()?;
                }
            }
            "--params" => {
                let path = args.next().ok_or("--params needs a path")?;
                params = serde_json::from_str(&std::fs::read_to_string(path)?)?;
            }
            "--ideal" => params = RigParams::ideal(),
            "--set" => sets.push(args.next().ok_or("--set needs key=value")?),
            "--markers" => opts.markers = true,
            "--quality" => opts.quality = true,
            "--out" => {
                out = Box::new(std::fs::File::create(
                    args.next().ok_or("--out needs a path")?,
                )?)
            }
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    if !sets.is_empty() {
        let mut v = serde_json::to_value(&params)?;
        for s in &sets {
            set_param(&mut v, s)?;
        }
        params = serde_json::from_value(v)?;
    }
    let mut rig = Rig::new(params, seed)?;
    let mut w = BufWriter::new(out);
    for t in tests {
        for f in run_test(&mut rig, t, opts)? {
            serde_json::to_writer(&mut w, &f)?;
            w.write_all(b"\n")?;
        }
    }
    w.flush()?;
    Ok(())
}
