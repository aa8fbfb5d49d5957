//! The view's own thread: it waits for snapshots (or plant frames) from the
//! real-time side and publishes each with its [`View`].

use crate::{PlantFrame, PoolRx, View, ViewError};
use priostack_engine::monitor::MonitorRx;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long the thread sleeps when nothing is waiting: well under the
/// fastest useful view rate.
const IDLE: Duration = Duration::from_millis(2);

/// A running view thread; [`ViewThread::finish`] publishes what is still
/// waiting and returns the view.
pub struct ViewThread {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<View>>,
}

impl ViewThread {
    /// Publish a controller's snapshots.
    pub fn of_monitor(mut view: View, mut rx: MonitorRx) -> Result<ViewThread, ViewError> {
        Self::spawn(move |stop| {
            loop {
                let done = stop.load(Ordering::Acquire);
                let mut any = false;
                while rx
                    .with_next(|snap, names| view.publish_snapshot(snap, names))
                    .is_some()
                {
                    any = true;
                }
                if done {
                    return view;
                }
                if !any {
                    std::thread::sleep(IDLE);
                }
            }
        })
    }

    /// Publish a plant's frames.
    pub fn of_plant(mut view: View, mut rx: PoolRx<PlantFrame>) -> Result<ViewThread, ViewError> {
        Self::spawn(move |stop| {
            loop {
                let done = stop.load(Ordering::Acquire);
                let mut any = false;
                while rx.with_next(|f| view.publish_plant(f)).is_some() {
                    any = true;
                }
                if done {
                    return view;
                }
                if !any {
                    std::thread::sleep(IDLE);
                }
            }
        })
    }

    fn spawn(
        body: impl FnOnce(Arc<AtomicBool>) -> View + Send + 'static,
    ) -> Result<ViewThread, ViewError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("priostack-foxglove".into())
            .spawn(move || body(flag))
            .map_err(ViewError::Thread)?;
        Ok(ViewThread {
            stop,
            thread: Some(thread),
        })
    }

    /// Publish what is waiting, stop, and return the view (its server still
    /// running until the view is dropped).
    pub fn finish(mut self) -> Option<View> {
        self.stop.store(true, Ordering::Release);
        self.thread.take()?.join().ok()
    }
}

impl Drop for ViewThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
