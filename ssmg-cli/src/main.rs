//! The `ssmg` command.

use std::process::ExitCode;

use clap::Parser;

/// `println!` that reports a failed write (a closed pipe, a full disk) as an error
/// instead of panicking: `emit!("{x}")?`.
macro_rules! emit {
    ($($arg:tt)*) => {
        crate::stdout_line(format_args!($($arg)*))
    };
}

mod args;
mod config;
mod demo;
mod eval;
mod partial;
mod replay;
mod ros2;
mod tools;

use args::{Cli, Command};

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // One line, as for every other error: clap's first line names the problem,
            // and for a missing argument the next line names the argument.
            let text = e.to_string();
            let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
            let mut first = lines
                .next()
                .unwrap_or("invalid arguments")
                .trim_start_matches("error: ")
                .to_owned();
            if e.kind() == ErrorKind::MissingRequiredArgument {
                let missing: Vec<&str> = lines.take_while(|l| !l.starts_with("Usage:")).collect();
                first = format!("{first} {}", missing.join(", "));
            }
            eprintln!("error: {first} (see ssmg --help)");
            return ExitCode::from(2);
        }
    };
    partial::remove_on_interrupt();
    let result = match &cli.command {
        Command::Skeleton(a) => tools::skeleton(a),
        Command::Plan(a) => tools::plan(a),
        Command::Demo(a) => demo::run(a),
        Command::Bench(a) => demo::bench(a),
        Command::Eval(a) => eval::run(a),
        Command::VlmCheck(a) => tools::vlm_check(a),
        Command::Replay(a) => replay::run(a),
        Command::Ros2(a) => ros2::run(a),
        Command::Config(a) => config::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader closed the pipe (`ssmg eval | head -1`): what it wanted it has.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::from(2)
        }
    }
}

/// Writes one line to stdout and flushes it.
fn stdout_line(args: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{args}")
        .and_then(|()| out.flush())
        .map_err(|e| anyhow::Error::new(e).context("stdout"))
}

/// Whether an error is a write to a pipe whose reader has gone.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The error and its causes on one line, each cause once: the library errors already
/// print their source, which the chain would repeat.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}
