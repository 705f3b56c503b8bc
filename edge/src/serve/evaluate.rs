//! `serve --test DIR`: the AP of each newly published model on a test
//! folder, on a thread of its own. Between evaluations it waits at least a
//! period, so that evaluating (a forward pass per test frame) takes a
//! bounded share of the CPU from the video and the rounds; a model
//! published meanwhile is evaluated at the next turn, the ones in between
//! are skipped.

use super::Report;
use crate::toot::TestSet;
use crate::train::Published;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::broadcast;

/// The evaluating thread; dropping it stops the thread.
pub struct Evaluator {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Evaluator {
    /// Evaluates every `period` the latest model in `published` if it is
    /// new (version 0, the starting model, first), sending each AP to `reports`.
    pub fn spawn(
        test: TestSet,
        published: Arc<Published>,
        period: Duration,
        reports: broadcast::Sender<Report>,
    ) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::Builder::new()
            .name("evaluate".into())
            .spawn(move || {
                let mut last = None;
                // Short sleeps, so that a stop is seen quickly.
                let tick = period.min(Duration::from_millis(100));
                let mut next = Instant::now();
                while !stopped.load(Ordering::Relaxed) {
                    if Instant::now() < next {
                        std::thread::sleep(tick);
                        continue;
                    }
                    let (version, detector) = published.latest_versioned();
                    if last != Some(version) {
                        match test.average_precision(&detector) {
                            // No report stream is not an error.
                            Ok(ap) => drop(reports.send(Report::Evaluated { version, ap })),
                            Err(e) => eprintln!("serve: evaluating model {version}: {e}"),
                        }
                        last = Some(version);
                    }
                    next = Instant::now() + period;
                }
            })?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for Evaluator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
