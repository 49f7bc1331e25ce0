//! The `clf-rig` process: exit codes, help, configuration errors naming the key.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Output};

fn clf_rig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run clf-rig")
}

#[test]
fn help_lists_the_subcommands_on_stdout_and_exits_0() {
    let out = clf_rig(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for sub in ["record", "sim", "recover", "dataset"] {
        assert!(text.contains(sub), "{sub} missing from:\n{text}");
    }
    let out = clf_rig(&["record", "--help"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--config", "--test", "--all", "--out", "--odisi", "--motor", "--gauge", "--quiet",
    ] {
        assert!(text.contains(flag), "{flag} missing from:\n{text}");
    }
}

#[test]
fn usage_errors_exit_2() {
    let out = clf_rig(&["record", "--config", "x.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--test"));
    let out = clf_rig(&["no-such-command"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_bad_configuration_names_the_key_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    // The shipped configuration with a stop force above its hard limit.
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/virtual-rig.toml"),
    )
    .unwrap();
    let edited = shipped.replace("stop_force_n = 0.10", "stop_force_n = 0.5");
    assert_ne!(edited, shipped);
    std::fs::write(&path, edited).unwrap();
    let out = clf_rig(&[
        "record",
        "--config",
        path.to_str().unwrap(),
        "--test",
        "cv3",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("safety.hard_force_limit_n"), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout: {:?}", out.stdout);

    let out = clf_rig(&["record", "--config", "/nonexistent/c.toml", "--all"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/c.toml"));
}

#[test]
fn ros2_flags_are_refused_where_they_cannot_apply() {
    // record --ros2 publishes live estimates: without --infer there are none.
    let out = clf_rig(&["record", "--config", "x.toml", "--test", "cv3", "--ros2"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("needs --infer"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // --ros2-streams without --ros2 is a clap usage error.
    let out = clf_rig(&[
        "infer",
        "--model",
        "m",
        "--odisi",
        "127.0.0.1:1",
        "--ros2-streams",
    ]);
    assert_eq!(out.status.code(), Some(2));
    // A domain id ROS 2 does not accept is refused by name before anything is opened.
    let out = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args([
            "infer",
            "--model",
            concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default"),
            "--odisi",
            "127.0.0.1:1",
            "--ros2",
        ])
        .env("ROS_DOMAIN_ID", "999")
        .env_remove("RUST_LOG")
        .output()
        .expect("run clf-rig");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    if cfg!(feature = "ros2") {
        assert!(err.contains("ROS_DOMAIN_ID=\"999\""), "{err}");
    } else {
        assert!(err.contains("built without ROS 2 support"), "{err}");
    }
}

/// Each refusal is said once on stderr: a usage error (carried with its exit code), a TOML
/// syntax error, a configuration that cannot be read.
#[test]
fn each_error_message_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[rig]\nkind = \"virtual\"\n[safety]\nhard_force_limit_n = = 1\n",
    )
    .unwrap();
    let missing = dir.path().join("missing.toml");
    let cases: [(Vec<&str>, &str); 3] = [
        (
            vec!["record", "--config", "x.toml", "--test", "cv3", "--ros2"],
            "it needs --infer MODEL",
        ),
        (
            vec!["record", "--config", bad.to_str().unwrap(), "--test", "cv3"],
            "expected nothing",
        ),
        (
            vec!["record", "--config", missing.to_str().unwrap(), "--all"],
            "No such file or directory",
        ),
    ];
    for (args, message) in cases {
        let out = clf_rig(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.matches(message).count(), 1, "{args:?}: {err}");
        assert_eq!(err.matches("ERROR").count(), 1, "{args:?}: {err}");
    }
}
