//! The `priostack` command line: check stacks, inspect robots, run controllers,
//! simulate and reproduce the paper's experiment.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod bench;
mod check;
mod ctl;
mod ctl_server;
mod exit;
mod experiment;
mod experiment_external;
mod foxglove_view;
mod monitor_server;
mod monitor_view;
mod new_plugin;
mod plot;
mod realtime;
mod replay;
mod robot;
mod run;
mod signals;
mod sim;
mod sim_robot;
mod wiring;

/// priostack: strict-priority task control with tactile and proximity sensing.
#[derive(Parser, Debug)]
#[command(name = "priostack", version, about, after_help = exit::HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Validate a stack file and load every plugin, without moving anything.
    Check(check::CheckArgs),
    /// Print frames and a point Jacobian of a URDF chain as JSON.
    Robot(robot::RobotArgs),
    /// Run a stack at its real rate on the transports it declares.
    Run(run::RunArgs),
    /// The simulator as its own process: publishes joint state, skin and ToF,
    /// applies the commands it receives, in real time.
    SimRobot(sim_robot::SimRobotArgs),
    /// Watch a running controller over zenoh (terminal view or JSON lines).
    Monitor(monitor_view::MonitorArgs),
    /// Change a running controller over zenoh: swap its stack, set a task
    /// parameter, switch a task off or on, stop it, or show its change log.
    Ctl(ctl::CtlArgs),
    /// Run a stack in lockstep with the built-in simulator and draw Fig. 6.
    Sim(sim::SimArgs),
    /// Re-run a stack on a recording (`sim --record`) and compare every command bit for bit.
    Replay(replay::ReplayArgs),
    /// The paper's experiment: stacks × starts × seeded repetitions, Table I.
    Experiment(experiment::ExperimentArgs),
    /// Write a ready-to-build out-of-tree task plugin (Rust crate or C project).
    NewPlugin(new_plugin::NewPluginArgs),
    /// Time the stack's cycle on simulated inputs: percentiles, stages, allocations.
    Bench(bench::BenchArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match dispatch(&cli.command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            if let Some(end) = e.downcast_ref::<exit::Ended>() {
                // The command printed its report, the reason in it.
                eprintln!("priostack: {} (exit code {})", end.what, end.code);
                return std::process::ExitCode::from(end.code);
            }
            // The whole chain on one line, each cause once.
            eprintln!("error: {}", exit::message(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch(command: &Command) -> Result<()> {
    match command {
        Command::Check(args) => check::run(args),
        Command::Robot(args) => robot::run(args),
        Command::Run(args) => run::run(args),
        Command::SimRobot(args) => sim_robot::run(args),
        Command::Monitor(args) => monitor_view::run(args),
        Command::Ctl(args) => ctl::run(args),
        Command::Sim(args) => sim::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::NewPlugin(args) => new_plugin::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Replay(args) => replay::run(args),
    }
}
