//! The `priostack` command line: check stacks, inspect robots, run controllers,
//! simulate and reproduce the paper's experiment.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod robot;

/// priostack: strict-priority task control with tactile and proximity sensing.
#[derive(Parser, Debug)]
#[command(name = "priostack", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print frames and a point Jacobian of a URDF chain as JSON.
    Robot(robot::RobotArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match dispatch(&cli.command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints the whole context chain on one line, without a backtrace.
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch(command: &Command) -> Result<()> {
    match command {
        Command::Robot(args) => robot::run(args),
    }
}
