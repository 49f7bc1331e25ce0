//! The `clf-rig` command line.

fn main() {
    eprintln!(
        "clf-rig {}: no subcommands are available yet",
        env!("CARGO_PKG_VERSION")
    );
    std::process::exit(2);
}
