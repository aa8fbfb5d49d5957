//! The monitoring server of `priostack run`: a thread that drains the
//! cycle's snapshot queue and publishes over zenoh under the stack's key
//! prefix (schema in `docs/MONITORING.md`):
//!
//! - `PREFIX/state`: JSON state messages at `[monitor] rate_hz`;
//! - `PREFIX/health`: a small JSON health message once a second (also
//!   answered as a query), plus a liveliness token `PREFIX/alive`;
//! - `PREFIX/stack`: a queryable answering the loaded stack file and every
//!   plugin's name and version.
//!
//! Everything here runs off the control thread; the cycle only pushes
//! snapshots into a bounded queue and drops them when this thread is behind.

use anyhow::{Context, Result};
use priostack_engine::monitor::MonitorRx;
use serde_json::{Value, json};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

/// Sees every state message the server publishes (the recorder's tap).
pub type StateTap = priostack_record::MonitorTap;

/// A running monitoring server; stops when dropped.
pub struct MonitorServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl MonitorServer {
    /// Declare the keys under `prefix` and start publishing `rx`'s snapshots;
    /// `tap` sees every state message too (the recorder).
    pub fn start(
        session: zenoh::Session,
        prefix: &str,
        mut rx: MonitorRx,
        stack: Value,
        mut tap: Option<StateTap>,
    ) -> Result<MonitorServer> {
        let key = |k: &str| format!("{prefix}/{k}");
        let state_pub = session
            .declare_publisher(key("state"))
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring zenoh publisher `{}`", key("state")))?;
        let health_pub = session
            .declare_publisher(key("health"))
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring zenoh publisher `{}`", key("health")))?;
        let stack_text = stack.to_string();
        let stack_key = key("stack");
        let stack_q = session
            .declare_queryable(&stack_key)
            .callback(move |query| {
                let _ = query
                    .reply(query.key_expr().clone(), stack_text.clone())
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring zenoh queryable `{stack_key}`"))?;
        let health = Arc::new(Mutex::new(
            json!({"schema": priostack_engine::monitor::SCHEMA, "status": "starting"}).to_string(),
        ));
        let health_q = {
            let health = Arc::clone(&health);
            session
                .declare_queryable(key("health"))
                .callback(move |query| {
                    let text = health.lock().map(|h| h.clone()).unwrap_or_default();
                    let _ = query
                        .reply(query.key_expr().clone(), text)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait();
                })
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("declaring zenoh queryable `{}`", key("health")))?
        };
        let token = session
            .liveliness()
            .declare_token(key("alive"))
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring liveliness token `{}`", key("alive")))?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop_flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("priostack-monitor".into())
            .spawn(move || {
                // Declarations live as long as the thread.
                let _keep = (stack_q, health_q, token);
                let started = Instant::now();
                let mut last_health = None::<Instant>;
                let mut published = 0u64;
                let mut last_state: Option<Value> = None;
                loop {
                    let stopping = stop_flag.load(Ordering::Relaxed);
                    while let Some(v) = rx.next_json() {
                        let _ = state_pub.put(v.to_string()).wait();
                        published += 1;
                        if let Some(tap) = tap.as_mut() {
                            tap(&v);
                        }
                        last_state = Some(v);
                    }
                    if last_health.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) || stopping {
                        last_health = Some(Instant::now());
                        let h = match &last_state {
                            Some(s) => json!({
                                "schema": priostack_engine::monitor::SCHEMA,
                                "status": if stopping { "exited" } else { s["status"].as_str().unwrap_or("?") },
                                "time": s["time"],
                                "cycle": s["cycle"],
                                "uptime_s": started.elapsed().as_secs_f64(),
                                "published": published,
                                "dropped": s["monitor"]["dropped"],
                                "overruns": s["overruns"],
                                "stop_reason": s["stop_reason"],
                            }),
                            None => json!({"schema": priostack_engine::monitor::SCHEMA, "status": "starting",
                                           "uptime_s": started.elapsed().as_secs_f64()}),
                        };
                        let text = h.to_string();
                        if let Ok(mut g) = health.lock() {
                            g.clone_from(&text);
                        }
                        let _ = health_pub.put(text).wait();
                    }
                    if stopping {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            })
            .context("starting the monitoring thread")?;
        Ok(MonitorServer {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for MonitorServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
