//! `priostack ctl`: change a running controller over zenoh (the server side
//! is `ctl_server.rs`): swap its stack, set one task parameter, switch a
//! task off or on, stop it, or show its stack and change log. Same
//! `--connect` / `--prefix` conventions as `priostack monitor`. Exit code 0
//! when the controller accepted, 1 when it refused (the reason printed), 2
//! when no answer came.

use anyhow::{Context, Result};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Duration;
use zenoh::Wait;

/// Arguments of `priostack ctl`.
#[derive(clap::Args, Debug)]
pub struct CtlArgs {
    /// zenoh endpoint of the controller (or its router).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// Key prefix of the controller (`[monitor] key_prefix`).
    #[arg(long, default_value = "priostack/panda")]
    pub prefix: String,
    /// A zenoh JSON5 configuration for the session (for example the
    /// operator's TLS certificate and credentials under
    /// `configs/zenoh/secure.json5`); `--connect` overrides its endpoints.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Print the controller's JSON answer instead of a sentence.
    #[arg(long)]
    pub json: bool,
    /// Seconds to wait for the answer (a swap loads plugins first).
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    #[command(subcommand)]
    pub request: Request,
}

/// What to ask.
#[derive(clap::Subcommand, Debug)]
pub enum Request {
    /// Swap the running stack for STACK (validated, loaded and created by the
    /// controller off its control thread; robot, inputs and output must stay).
    Swap {
        /// The new stack file.
        stack: PathBuf,
    },
    /// Set one parameter of a running task, e.g. `trajectory.peak_velocity 0.03`
    /// (a TOML value; the task is re-created with it and swapped in).
    Set {
        /// TASK.PARAM (nested tables with dots: `avoid.activation.full`).
        param: String,
        /// The new value (TOML: `0.03`, `[1, 2]`, `"text"`).
        value: String,
    },
    /// Ramp a task back in.
    Enable {
        /// The task's name.
        task: String,
    },
    /// Ramp a task out (it keeps running; its weight goes to 0 over 0.2 s).
    Disable {
        /// The task's name.
        task: String,
    },
    /// Safe stop.
    Stop,
    /// The running stack (text, plugins, versions) and the change log.
    Status,
}

/// Run `priostack ctl`.
pub fn run(args: &CtlArgs) -> Result<()> {
    let user = std::env::var("USER").unwrap_or_else(|_| "?".into());
    let (verb, mut payload) = match &args.request {
        Request::Swap { stack } => {
            let text = std::fs::read_to_string(stack)
                .with_context(|| format!("reading {}", stack.display()))?;
            let path = std::path::absolute(stack).unwrap_or_else(|_| stack.clone());
            (
                "swap",
                json!({"path": path.display().to_string(), "text": text}),
            )
        }
        Request::Set { param, value } => ("set", json!({"param": param, "value": value})),
        Request::Enable { task } => ("enable", json!({"task": task})),
        Request::Disable { task } => ("disable", json!({"task": task})),
        Request::Stop => ("stop", json!({})),
        Request::Status => ("status", json!({})),
    };
    payload["user"] = json!(user);
    let session = priostack_zenoh::open_session(&priostack_zenoh::ZenohConfig {
        config_file: args.zenoh_config.clone(),
        mode: Some("client".into()),
        listen: Vec::new(),
        connect: args.connect.clone(),
        multicast_scouting: false,
    })
    .with_context(|| format!("connecting to {}", args.connect.join(", ")))?;
    let key = format!("{}/ctl/{verb}", args.prefix);
    let replies = session
        .get(&key)
        .payload(payload.to_string())
        .timeout(Duration::from_secs_f64(args.timeout))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("querying `{key}`"))?;
    let Some(answer) = replies.recv().ok().and_then(|r| {
        r.result()
            .ok()
            .and_then(|s| s.payload().try_to_string().ok().map(|t| t.into_owned()))
    }) else {
        eprintln!(
            "no answer on `{key}` within {} s: is a controller with `[monitor] key_prefix = \"{}\"` running there (and may this session query it)?",
            args.timeout, args.prefix
        );
        std::process::exit(2);
    };
    let v: Value = serde_json::from_str(&answer).context("the controller's answer")?;
    if args.json {
        println!("{v}");
    } else if v["ok"] == true {
        match verb {
            "status" => print_status(&v),
            _ => println!(
                "accepted: {} from cycle {} (t = {:.3} s)",
                v["change"],
                v["cycle"],
                v["time"].as_f64().unwrap_or(f64::NAN)
            ),
        }
    }
    if v["ok"] != true {
        if !args.json {
            eprintln!("refused: {}", v["error"].as_str().unwrap_or("?"));
        }
        std::process::exit(1);
    }
    Ok(())
}

fn print_status(v: &Value) {
    println!("stack {}", v["path"].as_str().unwrap_or("?"));
    for t in v["tasks"].as_array().into_iter().flatten() {
        println!(
            "{:<3} {:<15} {:<18} {:<9} {}",
            t["priority"],
            t["name"].as_str().unwrap_or("?"),
            t["plugin"].as_str().unwrap_or("?"),
            t["version"].as_str().unwrap_or("?"),
            if t["enabled"] == true { "on" } else { "off" }
        );
    }
    let changes = v["changes"].as_array().cloned().unwrap_or_default();
    if changes.is_empty() {
        println!("no changes");
    }
    for c in changes {
        println!(
            "{:.3}  {:<8} {:<10} {}  {}",
            c["unix_time"].as_f64().unwrap_or(0.0),
            c["request"].as_str().unwrap_or("?"),
            c["user"].as_str().unwrap_or("?"),
            if c["ok"] == true {
                format!("accepted from cycle {}", c["cycle"])
            } else {
                format!("refused: {}", c["error"].as_str().unwrap_or("?"))
            },
            c["what"]
        );
    }
}
