//! One rig description: every command's rig is its configuration, flags only override it, and
//! every bounded value is refused by the binary, by name, outside its range.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use clap::Parser;
use clf_rig::cli::{Cli, Command as Sub};
use clf_rig::config::{BOUNDS, Config};
use clf_rig::rig;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn clf_rig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run clf-rig")
}

/// The rig each command would run with for `argv` (after `clf-rig`).
fn resolved(argv: &[&str]) -> Config {
    let cli = Cli::try_parse_from(std::iter::once("clf-rig").chain(argv.iter().copied())).unwrap();
    match cli.command {
        Sub::Record(a) => clf_rig::commands::record::rig_config(&a),
        Sub::Infer(a) => clf_rig::commands::infer::rig_config(&a),
        Sub::Sim(a) => clf_rig::commands::sim::rig_config(&a),
        other => panic!("{other:?}"),
    }
    .unwrap()
}

/// What must agree between a command and its configuration.
fn rig_facts(
    c: &Config,
) -> (
    f64,
    actuator::units::Direction,
    f64,
    f64,
    odisi::CrcMode,
    u8,
    u32,
) {
    let d = rig::motor_driver_config(c);
    (
        d.screw.lead_mm_per_rev,
        d.screw.direction,
        d.travel.min_mm,
        d.travel.max_mm,
        rig::odisi_client_config(c, None).decoder.crc_mode,
        c.odisi.channel,
        d.baud,
    )
}

/// A hardware configuration that differs from the built-in one in every value checked here.
const VARIANT: &str = r#"
[rig]
kind = "hardware"
[odisi]
address = "192.0.2.20:50001"
channel = 3
crc = "buypass_no_crlf"
[motor]
port = "/dev/ttyUSB7"
baud = 1000000
id = 4
lead_mm_per_rev = 3.0
direction = "reversed"
[gauge]
port = "/dev/ttyACM7"
baud = 38400
[safety]
hard_force_limit_n = 0.25
gauge_silence_ms = 200
strain_silence_ms = 400
travel_min_mm = -2.0
travel_max_mm = 15.0
return_after_abort = true
"#;

#[test]
fn every_command_runs_the_rig_of_its_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let variant = dir.path().join("variant.toml");
    std::fs::write(&variant, VARIANT).unwrap();
    let hardware = root().join("examples/hardware.toml");
    let model = root().join("models/default");
    let m = model.to_str().unwrap();
    for file in [&hardware, &variant] {
        let f = file.to_str().unwrap();
        let want = rig_facts(&Config::load(file).unwrap());
        for argv in [
            vec!["record", "--config", f, "--test", "cv1"],
            vec!["infer", "--model", m, "--config", f],
            vec!["sim", "--config", f],
        ] {
            assert_eq!(rig_facts(&resolved(&argv)), want, "{argv:?}");
        }
        let vr = rig::virtual_rig_config(&resolved(&["sim", "--config", f])).unwrap();
        let c = Config::load(file).unwrap();
        assert_eq!(
            vr.params.tendon.screw_lead_mm_per_rev,
            c.motor.lead_mm_per_rev
        );
        assert_eq!(vr.gauge.wire.map(|w| w.baud), Some(c.gauge.baud));
    }
    // Without a file, infer and sim run the built-in configuration (infer's lead was once the
    // driver crate's 4 mm/rev while everything else used 2).
    let builtin = rig_facts(&Config::default());
    assert_eq!(rig_facts(&resolved(&["infer", "--model", m])), builtin);
    assert_eq!(rig_facts(&resolved(&["sim"])), builtin);
    assert_eq!(Config::default().motor.lead_mm_per_rev, 2.0);
    // The built-in configuration is the shipped virtual rig's in every value checked here but
    // the bus speed (57 600, the XM430's factory setting, against the simulated 1 Mbaud).
    let shipped = Config::load(&root().join("examples/virtual-rig.toml")).unwrap();
    let (l, d, lo, hi, crc, ch, _) = rig_facts(&shipped);
    let (bl, bd, blo, bhi, bcrc, bch, _) = builtin;
    assert_eq!((l, d, lo, hi, crc, ch), (bl, bd, blo, bhi, bcrc, bch));

    // Flags override the file and nothing else.
    let f = variant.to_str().unwrap();
    let c = resolved(&[
        "infer",
        "--model",
        m,
        "--config",
        f,
        "--lead",
        "2.5",
        "--channel",
        "2",
        "--odisi",
        "10.0.0.1",
    ]);
    assert_eq!(c.motor.lead_mm_per_rev, 2.5);
    assert_eq!(c.odisi.channel, 2);
    assert_eq!(c.odisi.address, "10.0.0.1:50000");
    assert_eq!(c.motor.direction, actuator::units::Direction::Reversed);
    assert_eq!(c.odisi.crc, odisi::CrcMode::BuypassNoCrlf);
}

/// `key` of examples/virtual-rig.toml set to `value`, written to a file in `dir`.
fn config_with(dir: &Path, key: &str, value: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("examples/virtual-rig.toml")).unwrap();
    let mut table: toml::Table = toml::from_str(&text).unwrap();
    let (section, field) = key.split_once('.').unwrap();
    let v: toml::Value =
        toml::from_str::<toml::Table>(&format!("v = {value}")).unwrap()["v"].clone();
    table[section]
        .as_table_mut()
        .unwrap()
        .insert(field.into(), v);
    let path = dir.join(format!("{key}.toml"));
    std::fs::write(&path, toml::to_string(&table).unwrap()).unwrap();
    path
}

/// `record --config PATH --test cv1 --out DIR ARGV_TAIL...`, `DIR` beside the configuration.
fn record_cv1(path: &Path, argv_tail: &[&str]) -> (Output, PathBuf) {
    let out_dir = path.parent().unwrap().join("out");
    let mut argv = vec![
        "record",
        "--config",
        path.to_str().unwrap(),
        "--test",
        "cv1",
        "--out",
    ];
    argv.push(out_dir.to_str().unwrap());
    argv.extend(argv_tail);
    (clf_rig(&argv), out_dir)
}

fn refused(path: &Path, argv_tail: &[&str]) -> String {
    let (out, out_dir) = record_cv1(path, argv_tail);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{path:?}: {err}");
    assert!(!out_dir.exists(), "nothing recorded: {path:?}");
    err
}

/// The values of issue reports that defeated the interlocks, and every other bound, are
/// refused by `record` naming the key and its range, before any device is touched.
#[test]
fn record_refuses_every_value_outside_its_bounds_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for (key, value) in [
        ("protocol.approach_speed_mm_s", "1000.0"),
        ("safety.strain_silence_ms", "1e8"),
        ("safety.hard_force_limit_n", "1000.0"),
        ("virtual_rig.strain_rate_hz", "1e6"),
    ] {
        let err = refused(&config_with(dir.path(), key, value), &[]);
        assert!(
            err.contains(key) && err.contains("outside its range"),
            "{key}: {err}"
        );
    }
    let integer = [
        "odisi.gauge_count",
        "motor.profile_acceleration",
        "motor.bus_watchdog_ms",
        "gauge.reply_timeout_ms",
        "protocol.repetitions",
    ];
    for b in BOUNDS {
        let above = b.max * 10.0 + 1.0;
        #[allow(clippy::cast_possible_truncation)]
        let value = if integer.contains(&b.key) {
            format!("{}", above as i64)
        } else {
            format!("{above:?}")
        };
        let err = refused(&config_with(dir.path(), b.key, &value), &[]);
        assert!(err.contains(b.key), "{}: {err}", b.key);
        assert!(
            err.contains(&format!("[{}, {}]", b.min, b.max)),
            "{}: {err}",
            b.key
        );
    }
}

/// An empty file and a file without `[safety]` are refused by every command that reads one.
#[test]
fn no_command_runs_without_a_safety_section() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.toml");
    std::fs::write(&empty, "").unwrap();
    let no_safety = dir.path().join("no-safety.toml");
    let text = std::fs::read_to_string(root().join("examples/virtual-rig.toml")).unwrap();
    let cut = text.find("[safety]").unwrap();
    let end = text.find("[output]").unwrap();
    std::fs::write(&no_safety, format!("{}{}", &text[..cut], &text[end..])).unwrap();
    let model = root().join("models/default");
    for file in [&empty, &no_safety] {
        let f = file.to_str().unwrap();
        let err = refused(file, &[]);
        assert!(err.contains("[safety]"), "{err}");
        for argv in [
            vec!["sim", "--config", f],
            vec!["infer", "--model", model.to_str().unwrap(), "--config", f],
        ] {
            let out = clf_rig(&argv);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{argv:?}: {err}");
            assert!(err.contains("[safety]"), "{argv:?}: {err}");
        }
    }
}

/// The README's safety section shows the bounds the binary enforces, generated from them.
#[test]
fn the_readme_lists_every_bound() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let table = Config::bounds_table();
    if !readme.contains(&table) {
        panic!("README.md's safety section must contain this table:\n{table}");
    }
}

/// The layering of the binary: `cli.rs` declares every command's arguments and imports nothing
/// from the commands; no command imports another (shared work lives in the library modules). A
/// command split into a folder (`commands/record/`) may use its own parts (`super::`), never a
/// sibling's (`super::super::`).
#[test]
fn commands_import_no_sibling_and_cli_imports_no_command() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let cli = std::fs::read_to_string(src.join("cli.rs")).unwrap();
    assert!(!cli.contains("commands::"), "cli.rs imports from commands");
    let mut files = Vec::new();
    for entry in std::fs::read_dir(src.join("commands")).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            for part in std::fs::read_dir(&path).unwrap() {
                files.push((part.unwrap().path(), true));
            }
        } else {
            files.push((path, false));
        }
    }
    assert!(files.len() > 10, "{files:?}");
    for (path, in_folder) in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let bad: &[&str] = if in_folder {
            &["crate::commands", "super::super"]
        } else {
            &["crate::commands", "super::"]
        };
        for bad in bad {
            let uses: Vec<&str> = text
                .lines()
                .filter(|l| l.contains(bad) && !l.trim_start().starts_with("//"))
                // A file's own test module.
                .filter(|l| l.trim() != "use super::*;")
                .collect();
            assert!(uses.is_empty(), "{}: {uses:?}", path.display());
        }
    }
}

/// A recording that an interlock ends early exits 3, and says why on stderr even with
/// `--quiet` (which silences the progress only); the summary line on stdout names it too.
#[test]
fn an_interlock_is_said_on_stderr_even_with_quiet() {
    let dir = tempfile::tempdir().unwrap();
    // The approach gives up after 0.3 mm, long before cv1's contact.
    let path = config_with(dir.path(), "protocol.max_approach_mm", "0.3");
    let (out, out_dir) = record_cv1(&path, &["--quiet"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["outcome"], "no-contact", "{report}");
    let line = err
        .lines()
        .find(|l| l.contains("WARN") && l.contains("cv1:"))
        .unwrap_or_else(|| panic!("no warning naming the interlock:\n{err}"));
    assert!(line.contains("(no-contact)"), "{line}");
    assert!(out_dir.join("cv1.mcap").exists());
}
