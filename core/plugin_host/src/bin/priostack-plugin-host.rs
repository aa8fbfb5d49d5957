//! `priostack-plugin-host`: runs one task plugin for a controller that
//! started it (see core/plugin_host/src/child.rs). Not meant to be started
//! by hand: the controller passes the stack text on stdin and reads one
//! status line back.

use clap::Parser;
use priostack_plugin_host::child::{self, HostArgs};
use std::io::Read;
use std::path::PathBuf;

/// One isolated task plugin, served to the controller that started it.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The stack file (for relative paths in it).
    #[arg(long)]
    stack: PathBuf,
    /// The task's index in `[[task]]`.
    #[arg(long)]
    task: usize,
    /// The plugin library.
    #[arg(long)]
    plugin: PathBuf,
    /// Prefix of the iceoryx2 services the controller created.
    #[arg(long)]
    service: String,
    /// The address-space limit set by the controller, MiB.
    #[arg(long)]
    memory_mb: f64,
    /// Most contacts per request.
    #[arg(long, default_value_t = 0)]
    contacts: usize,
    /// Most obstacles per request.
    #[arg(long, default_value_t = 0)]
    obstacles: usize,
    /// Largest payload of each used input, bytes (once per input, in order).
    #[arg(long)]
    input_bytes: Vec<usize>,
}

fn main() {
    let args = Args::parse();
    let mut text = String::new();
    if let Err(e) = std::io::stdin().read_to_string(&mut text) {
        println!("error reading the stack text on stdin: {e}");
        std::process::exit(child::EXIT_START);
    }
    let code = child::serve(
        &HostArgs {
            stack: args.stack,
            task: args.task,
            plugin: args.plugin,
            service: args.service,
            memory_mb: args.memory_mb,
            contacts: args.contacts,
            obstacles: args.obstacles,
            input_bytes: args.input_bytes,
        },
        &text,
    );
    std::process::exit(code);
}
