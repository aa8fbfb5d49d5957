//! The controller's side of `priostack ctl`: zenoh queryables under
//! `PREFIX/ctl/` answered by one worker thread, which prepares each change
//! off the control thread and hands it to the loop's `RemoteHook`
//! (`core/engine/src/control/remote.rs`):
//!
//! | key | payload (JSON) | what |
//! |---|---|---|
//! | `PREFIX/ctl/status` | `{}` | the stack (path, text, tasks with plugins, versions, on/off) and the change log |
//! | `PREFIX/ctl/swap` | `{"path", "text"}` | parse, validate, load and create a new stack; swap at a cycle boundary |
//! | `PREFIX/ctl/set` | `{"param": "TASK.PARAM", "value": "TOML value"}` | the running stack with one task parameter changed, swapped in the same way (the task's own `Params` validate it when its plugin is created) |
//! | `PREFIX/ctl/enable`, `PREFIX/ctl/disable` | `{"task"}` | ramp a task's weight back to 1 or to 0 |
//! | `PREFIX/ctl/stop` | `{}` | safe stop |
//!
//! Every payload may carry `"user"` (recorded in the change log; it is
//! what the client says, the zenoh access control of
//! `configs/zenoh/secure.json5` is what authenticates). Every request gets
//! one JSON answer: `{"ok": true, "cycle": N, "time": t, ...}` or `{"ok":
//! false, "error": "..."}` (a stack error keeps its `file:line:column`).
//! Writes are refused unless the stack sets `[monitor] allow_remote_writes
//! = true`. One change is in flight at a time (the worker takes requests in
//! order); at most [`PENDING`] wait, more are answered "busy" at once and
//! counted. The control thread only ever sees finished changes.

use anyhow::{Context, Result};
use priostack_engine::config::Stack;
use priostack_engine::control::remote::{Change, Outcome, RemoteTx};
use priostack_engine::cycle::Runtime;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::query::Query;

/// Requests waiting for the worker; more are answered "busy".
pub const PENDING: usize = 8;
/// How long the worker waits for the loop to take a change.
const APPLY_TIMEOUT: Duration = Duration::from_secs(5);
/// The verbs and whether they write.
const VERBS: [(&str, bool); 6] = [
    ("status", false),
    ("swap", true),
    ("set", true),
    ("enable", true),
    ("disable", true),
    ("stop", true),
];

/// What the worker knows of the running stack.
struct Current {
    path: PathBuf,
    text: String,
    joints: Vec<String>,
    rate_hz: f64,
    inputs: Vec<(String, String, String, String, Option<PathBuf>)>,
    output: (String, String),
    tasks: Vec<(String, String, String)>,
    enabled: Vec<bool>,
}

impl Current {
    fn of(rt: &Runtime) -> Current {
        let s = rt.stack();
        Current {
            path: s.path.clone(),
            text: s.text.clone(),
            joints: rt.model().joint_names().to_vec(),
            rate_hz: s.robot.rate_hz,
            inputs: s
                .inputs
                .values()
                .map(|i| {
                    (
                        i.name.clone(),
                        i.kind.as_str().to_owned(),
                        i.transport.as_str().to_owned(),
                        i.topic.clone(),
                        i.calibration.clone(),
                    )
                })
                .collect(),
            output: (
                s.output.transport.as_str().to_owned(),
                s.output.topic.clone(),
            ),
            tasks: rt
                .task_names()
                .zip(rt.task_plugins())
                .map(|(n, (p, v))| (n.to_owned(), p.to_owned(), v.to_owned()))
                .collect(),
            enabled: vec![true; rt.task_names().count()],
        }
    }

    /// Why `next` cannot replace the running stack, if it cannot: the
    /// loop's ports and the robot stay.
    fn unfit(&self, next: &Current) -> Option<String> {
        if next.joints != self.joints {
            return Some(format!(
                "the new stack's robot has joints [{}], the running one [{}]",
                next.joints.join(", "),
                self.joints.join(", ")
            ));
        }
        if (next.rate_hz - self.rate_hz).abs() > 1e-9 * self.rate_hz {
            return Some(format!(
                "the new stack runs at {} Hz, the running one at {} Hz",
                next.rate_hz, self.rate_hz
            ));
        }
        if next.inputs != self.inputs {
            return Some(
                "the new stack's inputs differ (names, kinds, transports, topics and calibration files must stay: the loop keeps its ports)".into(),
            );
        }
        if next.output != self.output {
            return Some("the new stack's [output] differs (transport and topic must stay)".into());
        }
        None
    }

    fn status(&self, log: &[Value]) -> Value {
        json!({
            "path": self.path.display().to_string(),
            "text": self.text,
            "tasks": self.tasks.iter().zip(&self.enabled).enumerate().map(|(i, ((n, p, v), on))| json!({
                "priority": i + 1, "name": n, "plugin": p, "version": v, "enabled": on,
            })).collect::<Vec<_>>(),
            "changes": log,
        })
    }
}

/// The running server; stops with its worker when dropped.
pub struct CtlServer {
    stop: Arc<AtomicBool>,
    busy: Arc<AtomicU64>,
    worker: Option<JoinHandle<()>>,
    _queryable: zenoh::query::Queryable<()>,
}

struct Job {
    verb: &'static str,
    query: Query,
}

impl CtlServer {
    /// Serve `PREFIX/ctl/*` on `session` for the loop behind `tx`, whose
    /// runtime is `rt` now.
    pub fn start(
        session: &zenoh::Session,
        prefix: &str,
        rt: &Runtime,
        tx: RemoteTx,
    ) -> Result<CtlServer> {
        let (jobs, rx) = mpsc::sync_channel::<Job>(PENDING);
        let busy = Arc::new(AtomicU64::new(0));
        let key = format!("{prefix}/ctl/*");
        let queryable = {
            let busy = busy.clone();
            let base = format!("{prefix}/ctl/");
            session
                .declare_queryable(&key)
                .callback(move |query| accept(&jobs, &base, query, &busy))
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("declaring zenoh queryable `{key}`"))?
        };
        let changes = session
            .declare_publisher(format!("{prefix}/changes"))
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring zenoh publisher `{prefix}/changes`"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let mut worker = Worker {
            tx,
            current: Current::of(rt),
            writes: rt.stack().monitor.allow_remote_writes,
            log: Vec::new(),
            changes,
            busy: busy.clone(),
        };
        let stop_flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("priostack-ctl".into())
            .spawn(move || {
                while !stop_flag.load(Ordering::Relaxed) {
                    match rx.recv_timeout(Duration::from_millis(50)) {
                        Ok(job) => worker.handle(job),
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                }
            })
            .context("starting the ctl thread")?;
        Ok(CtlServer {
            stop,
            busy,
            worker: Some(handle),
            _queryable: queryable,
        })
    }

    /// Requests answered "busy" so far.
    pub fn busy(&self) -> u64 {
        self.busy.load(Ordering::Relaxed)
    }
}

impl Drop for CtlServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

fn answer(query: &Query, v: &Value) {
    let _ = query
        .reply(query.key_expr().clone(), v.to_string())
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

/// In zenoh's thread: queue the request or answer at once.
fn accept(jobs: &SyncSender<Job>, base: &str, query: Query, busy: &AtomicU64) {
    let verb = query.key_expr().as_str().strip_prefix(base).unwrap_or("");
    let Some(&(verb, _)) = VERBS.iter().find(|(v, _)| *v == verb) else {
        let known: Vec<&str> = VERBS.iter().map(|(v, _)| *v).collect();
        answer(
            &query,
            &json!({"ok": false, "error": format!("unknown request `{verb}` (known: {})", known.join(", "))}),
        );
        return;
    };
    match jobs.try_send(Job { verb, query }) {
        Ok(()) => {}
        Err(TrySendError::Full(job)) => {
            let n = busy.fetch_add(1, Ordering::Relaxed) + 1;
            answer(
                &job.query,
                &json!({"ok": false, "busy": true,
                "error": format!("busy: {PENDING} requests are waiting ({n} refused so far); try again")}),
            );
        }
        Err(TrySendError::Disconnected(job)) => {
            answer(
                &job.query,
                &json!({"ok": false, "error": "the controller is shutting down"}),
            );
        }
    }
}

struct Worker {
    tx: RemoteTx,
    current: Current,
    writes: bool,
    log: Vec<Value>,
    changes: zenoh::pubsub::Publisher<'static>,
    busy: Arc<AtomicU64>,
}

/// A change prepared by the worker, with what to log and remember.
struct Prepared {
    change: Change,
    what: Value,
    next: Option<Current>,
    enable: Option<(usize, bool)>,
}

impl Worker {
    fn handle(&mut self, job: Job) {
        let req: Value = job
            .query
            .payload()
            .and_then(|p| p.try_to_string().ok().map(|s| s.into_owned()))
            .filter(|s| !s.trim().is_empty())
            .map_or(Ok(json!({})), |s| serde_json::from_str(&s))
            .unwrap_or_else(|e| json!({"__bad": e.to_string()}));
        let user = req["user"].as_str().unwrap_or("?").to_owned();
        let reply = if let Some(e) = req["__bad"].as_str() {
            json!({"ok": false, "error": format!("the request is not JSON: {e}")})
        } else if job.verb == "status" {
            let mut s = self.current.status(&self.log);
            s["ok"] = json!(true);
            s["busy_refused"] = json!(self.busy.load(Ordering::Relaxed));
            s
        } else if !self.writes {
            json!({"ok": false, "error": format!(
                "remote writes are off: the running stack {} does not set `[monitor] allow_remote_writes = true`",
                self.current.path.display())})
        } else {
            match self.prepare(job.verb, &req) {
                Err(e) => json!({"ok": false, "error": e}),
                Ok(p) => self.apply(p),
            }
        };
        if job.verb != "status" {
            let entry = json!({
                "unix_time": std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0.0, |d| d.as_secs_f64()),
                "request": job.verb,
                "user": user,
                "what": reply.get("change").cloned().unwrap_or(Value::Null),
                "ok": reply["ok"],
                "cycle": reply.get("cycle").cloned().unwrap_or(Value::Null),
                "error": reply.get("error").cloned().unwrap_or(Value::Null),
            });
            let _ = self.changes.put(entry.to_string()).wait();
            self.log.push(entry);
        }
        answer(&job.query, &reply);
    }

    fn task(&self, name: &str) -> Result<usize, String> {
        self.current
            .tasks
            .iter()
            .position(|(n, _, _)| n == name)
            .ok_or_else(|| {
                let names: Vec<&str> = self.current.tasks.iter().map(|t| t.0.as_str()).collect();
                format!(
                    "no task `{name}` in the running stack (tasks: {})",
                    names.join(", ")
                )
            })
    }

    fn prepare(&self, verb: &str, req: &Value) -> Result<Prepared, String> {
        Ok(match verb {
            "stop" => Prepared {
                change: Change::Stop,
                what: json!({"stop": true}),
                next: None,
                enable: None,
            },
            "enable" | "disable" => {
                let name = req["task"].as_str().ok_or("the request names no `task`")?;
                let task = self.task(name)?;
                let on = verb == "enable";
                Prepared {
                    change: Change::Enable { task, on },
                    what: json!({"task": name, "enabled": on}),
                    next: None,
                    enable: Some((task, on)),
                }
            }
            "swap" => {
                let text = req["text"]
                    .as_str()
                    .ok_or("the request carries no stack `text`")?;
                // Paths inside the file resolve on this machine, against
                // the folder of the path the client sends (`priostack ctl`
                // sends it absolute); a relative one is taken from the
                // running stack's folder.
                let path = PathBuf::from(req["path"].as_str().unwrap_or("remote.toml"));
                let path = if path.is_relative() {
                    self.current
                        .path
                        .parent()
                        .unwrap_or(Path::new("."))
                        .join(path)
                } else {
                    path
                };
                self.load(text, &path, json!({"swap": path.display().to_string()}))?
            }
            "set" => {
                let param = req["param"]
                    .as_str()
                    .ok_or("the request names no `param` (TASK.PARAM)")?;
                let value = req["value"]
                    .as_str()
                    .ok_or("the request carries no `value`")?;
                let (task, key) = param
                    .split_once('.')
                    .ok_or_else(|| format!("`{param}` is not TASK.PARAM"))?;
                self.task(task)?;
                let text = set_param(&self.current.text, task, key, value)?;
                let path = self.current.path.clone();
                // The locations in a refusal are in the edited text (not a
                // file anyone has): say which edit it was.
                self.load(&text, &path, json!({"set": param, "value": value}))
                    .map_err(|e| format!("setting {param} = {value}: {e}"))?
            }
            other => return Err(format!("unknown request `{other}`")),
        })
    }

    /// Parse, validate, load and create a stack off the control thread.
    fn load(&self, text: &str, path: &Path, what: Value) -> Result<Prepared, String> {
        let stack = Stack::from_str(text, path).map_err(|e| e.to_string())?;
        let rt = priostack_plugin_host::runtime(stack).map_err(|e| format!("{e:#}"))?;
        let next = Current::of(&rt);
        if let Some(why) = self.current.unfit(&next) {
            return Err(why);
        }
        Ok(Prepared {
            change: Change::Swap(Box::new(rt)),
            what,
            next: Some(next),
            enable: None,
        })
    }

    fn apply(&mut self, p: Prepared) -> Value {
        let asked = Instant::now();
        let id = match self.tx.submit(p.change) {
            Ok(id) => id,
            Err(_) => return json!({"ok": false, "error": "the control loop's queue is full"}),
        };
        loop {
            if let Some(reply) = self.tx.reply() {
                // The replaced (or refused) runtime is dropped here, off the
                // control thread: its plugins unload now.
                drop(reply.old);
                if reply.id != id {
                    continue;
                }
                return match reply.outcome {
                    Outcome::Applied { cycle, time } => {
                        if let Some(next) = p.next {
                            self.current = next;
                        }
                        if let Some((task, on)) = p.enable {
                            self.current.enabled[task] = on;
                        }
                        json!({"ok": true, "cycle": cycle, "time": time, "change": p.what,
                               "latency_ms": asked.elapsed().as_secs_f64() * 1e3})
                    }
                    Outcome::Refused(e) => {
                        json!({"ok": false, "error": format!("refused by the controller: {e}")})
                    }
                    Outcome::NoTask(t) => json!({"ok": false, "error": format!("no task {t}")}),
                };
            }
            if asked.elapsed() > APPLY_TIMEOUT {
                return json!({"ok": false, "error": format!(
                    "the control loop did not take the change within {APPLY_TIMEOUT:?} (has it ended?)")});
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// `text` with `[[task]] name = TASK`'s `params.KEY` (dots for nested
/// tables) set to the TOML value `value` (a bare word is taken as a string).
fn set_param(text: &str, task: &str, key: &str, value: &str) -> Result<String, String> {
    let mut doc: toml::Table =
        toml::from_str(text).map_err(|e| format!("the running stack: {e}"))?;
    let v: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => t.remove("v").expect("parsed v"),
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let tasks = doc
        .get_mut("task")
        .and_then(toml::Value::as_array_mut)
        .ok_or("the running stack has no [[task]]")?;
    let t = tasks
        .iter_mut()
        .filter_map(toml::Value::as_table_mut)
        .find(|t| t.get("name").and_then(toml::Value::as_str) == Some(task))
        .ok_or_else(|| format!("no task `{task}`"))?;
    let mut table = t
        .entry("params")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| format!("task `{task}`: `params` is not a table"))?;
    let parts: Vec<&str> = key.split('.').collect();
    for part in &parts[..parts.len() - 1] {
        table = table
            .entry(*part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| format!("task `{task}`: `{part}` is not a table"))?;
    }
    table.insert(parts[parts.len() - 1].to_owned(), v);
    toml::to_string(&doc).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_param_changes_one_value_and_keeps_the_rest() {
        let text = "[robot]\nurdf = \"a.urdf\"\n\n[[task]]\nname = \"a\"\nplugin = \"p\"\nparams = { gain = 1.0, activation = { on = 1.0 } }\n\n[[task]]\nname = \"b\"\nplugin = \"q\"\n";
        let out = set_param(text, "a", "activation.on", "2.5").unwrap();
        let doc: toml::Table = toml::from_str(&out).unwrap();
        let a = &doc["task"].as_array().unwrap()[0]["params"];
        assert_eq!(a["activation"]["on"].as_float(), Some(2.5));
        assert_eq!(a["gain"].as_float(), Some(1.0));
        let out = set_param(text, "b", "mode", "fast").unwrap();
        let doc: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(
            doc["task"].as_array().unwrap()[1]["params"]["mode"].as_str(),
            Some("fast")
        );
        assert!(
            set_param(text, "c", "gain", "1")
                .unwrap_err()
                .contains("no task `c`")
        );
    }
}
