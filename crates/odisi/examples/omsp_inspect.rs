//! First contact with an interrogator: what a capture (or a live stream) holds, which CRC
//! variant matches, and which metadata keys are present.
//!
//! ```sh
//! nc ODISI_HOST 50000 | head -z -n 10 > first10.omsp     # 10 NUL-terminated messages
//! cargo run -p odisi --example omsp_inspect -- first10.omsp
//! cargo run -p odisi --example omsp_inspect -- --live ODISI_HOST:50000   # reads 10 messages
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::io::Read;

use odisi::CrcMode;
use serde_json::Value;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let bytes = match args.as_slice() {
        [flag, addr] if flag == "--live" => live(addr, 10),
        [path] => std::fs::read(path).expect("read capture"),
        _ => {
            eprintln!("usage: omsp_inspect CAPTURE | omsp_inspect --live HOST:PORT");
            std::process::exit(2);
        }
    };
    let mut matches: BTreeMap<&str, usize> = BTreeMap::new();
    let mut keys: BTreeMap<String, usize> = BTreeMap::new();
    let mut frames = 0;
    for (i, frame) in bytes.split(|&b| b == 0).enumerate() {
        if frame.is_empty() {
            continue;
        }
        frames += 1;
        let n = frame.len();
        let trailer_ok = n >= 8 && &frame[n - 6..n - 4] == b"\r\n";
        let field = std::str::from_utf8(&frame[n.saturating_sub(4)..]).unwrap_or("????");
        let json = &frame[..n.saturating_sub(6)];
        let value: Option<Value> = serde_json::from_slice(json).ok();
        let kind = value
            .as_ref()
            .and_then(|v| v.get("message type"))
            .and_then(Value::as_str)
            .unwrap_or("?");
        let expected = u16::from_str_radix(field, 16).ok();
        let ok: Vec<&str> = CrcMode::ALL[..4]
            .iter()
            .filter(|m| expected.is_some() && m.compute(json) == expected)
            .map(|m| m.name())
            .collect();
        for m in &ok {
            *matches.entry(m).or_default() += 1;
        }
        println!(
            "#{i}: {kind}, {n} bytes, trailer {}, checksum field {field:?}, matches {}",
            if trailer_ok {
                "CRLF + 4 hex"
            } else {
                "UNEXPECTED"
            },
            if ok.is_empty() {
                "no variant".to_owned()
            } else {
                ok.join(", ")
            }
        );
        if let Some(v) = &value {
            collect_keys(v, kind, &mut keys);
        } else {
            println!(
                "    JSON does not parse: {:?}",
                String::from_utf8_lossy(&json[..json.len().min(120)])
            );
        }
    }
    println!("\n{frames} messages. CRC variants matching:");
    for (m, c) in &matches {
        println!("  {m}: {c} of {frames}");
    }
    if matches.is_empty() {
        println!(
            "  none: keep the default mode (mismatches are reported and frames delivered) and report this capture"
        );
    }
    println!("\nKeys seen (path: count). Keys this crate reads are listed in the crate README:");
    for (k, c) in &keys {
        println!("  {k}: {c}");
    }
}

fn collect_keys(v: &Value, prefix: &str, out: &mut BTreeMap<String, usize>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                let path = format!("{prefix}.{k}");
                *out.entry(path.clone()).or_default() += 1;
                if matches!(child, Value::Object(_) | Value::Array(_)) {
                    collect_keys(child, &path, out);
                }
            }
        }
        Value::Array(items) => {
            for item in items.iter().filter(|i| i.is_object()).take(1) {
                collect_keys(item, &format!("{prefix}[]"), out);
            }
        }
        _ => {}
    }
}

fn live(addr: &str, messages: usize) -> Vec<u8> {
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    while out.iter().filter(|&&b| b == 0).count() < messages {
        let n = s.read(&mut buf).expect("read");
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
    }
    out
}
