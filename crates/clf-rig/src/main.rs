//! The `clf-rig` command line (see the library docs for the subcommands and exit codes).

fn main() -> std::process::ExitCode {
    clf_rig::run()
}
