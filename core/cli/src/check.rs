//! `priostack check`: validate a stack file and load every plugin without
//! moving anything.

use anyhow::Result;
use priostack_engine::config::Stack;
use std::path::PathBuf;

/// Arguments of `priostack check`.
#[derive(clap::Args, Debug)]
pub struct CheckArgs {
    /// Stack file.
    pub stack: PathBuf,
}

/// Load the stack and its plugins; print the resolved stack.
pub fn run(args: &CheckArgs) -> Result<()> {
    let stack = Stack::load(&args.stack)?;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let stack = runtime.stack();
    let model = runtime.model();
    println!("stack {}: ok", stack.path.display());
    println!(
        "robot {} → {} ({} joints, {} links), {} Hz",
        stack.robot.base,
        stack.robot.tip,
        model.dof(),
        model.link_names().len(),
        stack.robot.rate_hz
    );
    for (name, input) in &stack.inputs {
        println!(
            "input {name}: {} via {:?} on `{}` (max age {} ms, on stale: {:?})",
            input.kind.as_str(),
            input.transport,
            input.topic,
            input.max_age_ms,
            input.on_stale
        );
    }
    println!("priority  task            plugin             version   inputs");
    for (i, ((name, (plugin, version)), task)) in runtime
        .task_names()
        .zip(runtime.task_plugins())
        .zip(&stack.tasks)
        .enumerate()
    {
        println!(
            "{:<9} {name:<15} {plugin:<18} {version:<9} {}",
            i + 1,
            task.uses.join(",")
        );
    }
    Ok(())
}
