//! `wriggler`: the command line ([`wriggler_cli`]) with every plugin crate linked.

fn main() -> std::process::ExitCode {
    wriggler::link_all();
    wriggler_cli::main()
}
