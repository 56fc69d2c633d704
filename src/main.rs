//! The `covsim` command line. Each subcommand lives in `cli/`; errors are reported here.

mod cli;

use std::process::ExitCode;

use clap::Parser;

// An allocator that keeps freed memory for reuse: training frees and re-allocates the same
// activation buffers every step, and the system allocator returned them to the kernel, whose
// page faults cost about a third of a candle training step.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<cli::VerdictFailed>().is_some() => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::from(3)
        }
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", each said once: covsim's errors name their file
/// and include their cause in their own message, which the chain would otherwise repeat.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}
