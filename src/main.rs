//! The `hoi-gpu` command line: parse, then call the library.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run()
}
