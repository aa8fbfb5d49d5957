//! `priostack monitor`: watch a running controller over zenoh. By default a
//! live terminal view (ratatui): tasks with activation bars and residuals,
//! contacts, obstacle distances, cycle-time statistics and faults. With
//! `--json` (or when stdout is not a terminal) it prints state messages as
//! JSON lines instead, `--count N` of them.

use anyhow::{Context, Result, bail};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table};
use serde_json::Value;
use std::io::IsTerminal;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Arguments of `priostack monitor`.
#[derive(clap::Args, Debug)]
pub struct MonitorArgs {
    /// zenoh endpoint of the controller.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// Key prefix of the controller (`[monitor] key_prefix`).
    #[arg(long, default_value = "priostack/panda")]
    pub prefix: String,
    /// Print state messages as JSON lines instead of the terminal view.
    #[arg(long)]
    pub json: bool,
    /// With --json: exit after this many state messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// Give up when nothing arrives for this many seconds (0: wait forever).
    #[arg(long, default_value_t = 0.0)]
    pub timeout: f64,
}

fn session(args: &MonitorArgs) -> Result<zenoh::Session> {
    let config = priostack_zenoh::ZenohConfig {
        config_file: None,
        mode: Some("client".into()),
        listen: Vec::new(),
        connect: args.connect.clone(),
        multicast_scouting: false,
    };
    // The controller may not be listening yet: retry for a while.
    let give_up = Instant::now() + Duration::from_secs_f64(args.timeout.max(10.0));
    loop {
        match priostack_zenoh::open_session(&config) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() >= give_up => {
                return Err(e)
                    .with_context(|| format!("connecting to {}", args.connect.join(", ")));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

/// Ask the controller for its stack (one reply expected).
fn query_stack(session: &zenoh::Session, prefix: &str) -> Option<Value> {
    let replies = session
        .get(format!("{prefix}/stack"))
        .timeout(Duration::from_secs(3))
        .wait()
        .ok()?;
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            let text = sample.payload().try_to_string().ok()?;
            return serde_json::from_str(&text).ok();
        }
    }
    None
}

/// Run `priostack monitor`.
pub fn run(args: &MonitorArgs) -> Result<()> {
    let session = session(args)?;
    let latest: Arc<Mutex<(u64, Option<Value>)>> = Arc::new(Mutex::new((0, None)));
    let (tx, rx) = std::sync::mpsc::channel::<Value>();
    let sink = Arc::clone(&latest);
    let _sub = session
        .declare_subscriber(format!("{}/state", args.prefix))
        .callback(move |sample| {
            let Ok(text) = sample.payload().try_to_string() else {
                return;
            };
            if let Ok(v) = serde_json::from_str::<Value>(&text) {
                if let Ok(mut g) = sink.lock() {
                    g.0 += 1;
                    g.1 = Some(v.clone());
                }
                let _ = tx.send(v);
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if args.json || !std::io::stdout().is_terminal() {
        let stack = query_stack(&session, &args.prefix);
        if let Some(s) = &stack {
            println!("{}", serde_json::json!({"stack": s}));
        }
        let mut n = 0;
        let wait = if args.timeout > 0.0 {
            Duration::from_secs_f64(args.timeout)
        } else {
            Duration::from_secs(3600 * 24 * 365)
        };
        while args.count.is_none_or(|c| n < c) {
            match rx.recv_timeout(wait) {
                Ok(v) => {
                    println!("{v}");
                    n += 1;
                }
                Err(_) => bail!(
                    "no state on `{}/state` for {} s ({} received)",
                    args.prefix,
                    args.timeout,
                    n
                ),
            }
        }
        return Ok(());
    }
    let stack = query_stack(&session, &args.prefix);
    let mut terminal = ratatui::init();
    let result = (|| -> Result<()> {
        loop {
            let (count, state) = latest.lock().map(|g| g.clone()).unwrap_or_default();
            terminal.draw(|f| draw(f, args, stack.as_ref(), state.as_ref(), count))?;
            if event::poll(Duration::from_millis(100))?
                && let Event::Key(k) = event::read()?
                && (k.code == KeyCode::Char('q')
                    || k.code == KeyCode::Esc
                    || (k.code == KeyCode::Char('c')
                        && k.modifiers.contains(KeyModifiers::CONTROL)))
            {
                return Ok(());
            }
        }
    })();
    ratatui::restore();
    result
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// A text bar of `width` cells for `x` in [0, 1].
fn bar(x: f64, width: usize) -> String {
    let filled = ((x.clamp(0.0, 1.0)) * width as f64).round() as usize;
    format!("{}{}", "█".repeat(filled), "·".repeat(width - filled))
}

fn draw(
    frame: &mut ratatui::Frame,
    args: &MonitorArgs,
    stack: Option<&Value>,
    state: Option<&Value>,
    count: u64,
) {
    let areas = Layout::vertical([
        Constraint::Length(4),
        Constraint::Min(6),
        Constraint::Length(8),
        Constraint::Length(5),
    ])
    .split(frame.area());
    let title = format!(
        " priostack monitor · {} · {} ",
        args.prefix,
        stack
            .and_then(|s| s["path"].as_str())
            .unwrap_or("(stack not answered yet)")
    );
    let Some(s) = state else {
        frame.render_widget(
            Paragraph::new(format!(
                "waiting for {}/state on {} …  (q to quit)",
                args.prefix,
                args.connect.join(", ")
            ))
            .block(Block::default().borders(Borders::ALL).title(title)),
            frame.area(),
        );
        return;
    };
    let status = s["status"].as_str().unwrap_or("?");
    let color = match status {
        "running" => Color::Green,
        "stopping" => Color::Yellow,
        _ => Color::Red,
    };
    let c = &s["cycle_us"];
    let header = vec![
        Line::from(vec![
            Span::styled(
                format!(" {status} "),
                Style::default().bg(color).fg(Color::Black),
            ),
            Span::raw(format!(
                "  t = {:.2} s  cycle {}  messages {count}",
                f(&s["time"]),
                s["cycle"]
            )),
        ]),
        Line::from(format!(
            " cycle time p50 {:.1} µs  p99 {:.1} µs  max {:.1} µs   overruns {}   monitor drops {}",
            f(&c["p50"]),
            f(&c["p99"]),
            f(&c["max"]),
            s["overruns"],
            s["monitor"]["dropped"]
        )),
    ];
    frame.render_widget(
        Paragraph::new(header).block(Block::default().borders(Borders::ALL).title(title)),
        areas[0],
    );
    let rows: Vec<Row> = s["tasks"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default()
        .iter()
        .map(|t| {
            let a = f(&t["activation"]);
            let state = if t["dropped"].as_bool() == Some(true) {
                "dropped"
            } else if t["ran"].as_bool() == Some(true) {
                "ran"
            } else {
                "idle"
            };
            Row::new(vec![
                t["priority"].to_string(),
                t["name"].as_str().unwrap_or("?").to_owned(),
                format!(
                    "{} {}",
                    t["plugin"].as_str().unwrap_or("?"),
                    t["version"].as_str().unwrap_or("")
                ),
                format!("{} {a:.2}", bar(a, 20)),
                format!("{}/{}", t["rank"], t["rows"]),
                format!("{:.4}", f(&t["residual"])),
                state.to_owned(),
            ])
        })
        .collect();
    frame.render_widget(
        Table::new(
            rows,
            [
                Constraint::Length(3),
                Constraint::Length(14),
                Constraint::Length(18),
                Constraint::Length(26),
                Constraint::Length(6),
                Constraint::Length(10),
                Constraint::Length(8),
            ],
        )
        .header(
            Row::new(vec![
                "#",
                "task",
                "plugin",
                "activation",
                "rank",
                "residual",
                "",
            ])
            .style(Style::default().add_modifier(Modifier::BOLD)),
        )
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" tasks (priority order) "),
        ),
        areas[1],
    );
    let mut lines: Vec<Line> = Vec::new();
    for ct in s["contacts"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default()
    {
        lines.push(Line::from(format!(
            " contact  {:<12} {:>4} taxels  force {:8.1}",
            ct["link"].as_str().unwrap_or("?"),
            ct["taxels"],
            f(&ct["force"])
        )));
    }
    for o in s["obstacles"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default()
    {
        let d = f(&o["distance"]);
        lines.push(Line::from(format!(
            " obstacle sensor {:<2} d = {d:.3} m {}  ({} points)",
            o["sensor"],
            bar(1.0 - d / 0.3, 15),
            o["points"]
        )));
    }
    if lines.is_empty() {
        lines.push(Line::from(" no contacts, no obstacles"));
    }
    frame.render_widget(
        Paragraph::new(lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" contacts and obstacles "),
        ),
        areas[2],
    );
    let fl = &s["faults"];
    let fault_lines = vec![
        Line::from(format!(
            " task errors {}  bad outputs {}  stale cycles {}  refused samples {}  saturated {}  safe stops {}",
            fl["task_errors"],
            fl["bad_outputs"],
            fl["stale_cycles"],
            fl["rejected_samples"],
            fl["saturated_cycles"],
            fl["safe_stops"]
        )),
        Line::from(format!(
            " stop reason: {}",
            s["stop_reason"].as_str().unwrap_or("-")
        )),
        Line::from(format!(
            " last fault: {}",
            s["last_fault"].as_str().unwrap_or("-")
        )),
    ];
    frame.render_widget(
        Paragraph::new(fault_lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" faults (q quits) "),
        ),
        areas[3],
    );
}
