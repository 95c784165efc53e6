//! The worker pool that runs CPU kernels off the async runtime.
//!
//! - A fixed number of OS threads (`workers`) take jobs from one queue that admits at most
//!   `queue` jobs waiting beyond the running ones. [`Pool::submit`] never blocks: when the pool
//!   is full it answers [`SubmitError::QueueFull`] at once (the HTTP layer says 503 with
//!   `Retry-After`).
//! - Every job has a deadline. [`JobHandle::wait`] returns [`JobError::DeadlineExceeded`] when it
//!   passes and raises the job's stop flag; the kernel sees it through
//!   [`Stop`](crate::kernels::Stop) and returns early, so the worker is freed. A job whose deadline
//!   passed while it was still queued is skipped without running.
//! - A panicking job is caught with `catch_unwind`: the caller gets [`JobError::Panicked`] and the
//!   worker thread carries on with the next job.
//! - [`PoolStats`] counts queue depth, busy workers, completed, rejected, timed-out and panicked
//!   jobs for the metrics endpoint.
//!
//! Dropping the pool closes the queue; workers finish what is queued and exit.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, unbounded};
use tokio::sync::oneshot;

use crate::kernels::Stop;

/// What a running job is told about itself.
pub struct JobContext<'a> {
    /// Raised when the deadline passes; pass it to kernels.
    pub stop: Stop<'a>,
    /// Time the job spent waiting in the queue.
    pub queued: Duration,
    /// When the job must be done.
    pub deadline: Instant,
}

type Task = Box<dyn FnOnce(&JobContext<'_>) + Send + 'static>;

struct Job {
    task: Task,
    cancel: Arc<AtomicBool>,
    enqueued: Instant,
    deadline: Instant,
}

/// Counters and gauges of the pool, read by the metrics endpoint.
#[derive(Debug, Default)]
pub struct PoolStats {
    /// Jobs waiting in the queue.
    pub queued: AtomicUsize,
    /// Jobs admitted and not yet answered (queued + running): at most `workers + queue`.
    pub in_flight: AtomicUsize,
    /// Workers running a job.
    pub busy: AtomicUsize,
    /// Jobs that ran to completion (successfully or with a kernel error).
    pub completed: AtomicU64,
    /// Jobs refused because the queue was full.
    pub rejected: AtomicU64,
    /// Jobs that passed their deadline (cancelled or skipped).
    pub timed_out: AtomicU64,
    /// Jobs that panicked.
    pub panicked: AtomicU64,
}

/// Pool sizes.
#[derive(Debug, Clone, Copy)]
pub struct PoolConfig {
    /// Worker threads.
    pub workers: usize,
    /// Jobs that may wait beyond the running ones.
    pub queue: usize,
}

/// Why a job could not be queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SubmitError {
    /// All workers are busy and the queue is full.
    #[error("the job queue is full")]
    QueueFull,
    /// The pool is shutting down.
    #[error("the pool is shut down")]
    Closed,
}

/// Why a queued job produced no value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JobError {
    /// The deadline passed; the job was cancelled or skipped.
    #[error("the job ran past its deadline")]
    DeadlineExceeded,
    /// The job panicked; the message is for logs only.
    #[error("the job panicked: {0}")]
    Panicked(String),
}

/// A fixed set of worker threads behind a bounded queue.
pub struct Pool {
    tx: Option<Sender<Job>>,
    workers: Vec<JoinHandle<()>>,
    stats: Arc<PoolStats>,
    config: PoolConfig,
}

impl Pool {
    /// Starts `config.workers` threads (at least one).
    pub fn new(config: PoolConfig) -> Self {
        let config = PoolConfig {
            workers: config.workers.max(1),
            queue: config.queue,
        };
        // Admission is counted in `in_flight` (queued + running <= workers + queue), so a worker
        // that has just answered and not yet gone back to the channel still frees its slot.
        let (tx, rx) = unbounded::<Job>();
        let stats = Arc::new(PoolStats::default());
        let workers = (0..config.workers)
            .map(|i| {
                let rx = rx.clone();
                let stats = stats.clone();
                std::thread::Builder::new()
                    .name(format!("fovea-worker-{i}"))
                    .spawn(move || worker_loop(&rx, &stats))
                    .expect("spawn worker thread")
            })
            .collect();
        Self {
            tx: Some(tx),
            workers,
            stats,
            config,
        }
    }

    /// The pool's sizes.
    pub fn config(&self) -> PoolConfig {
        self.config
    }

    /// The pool's counters.
    pub fn stats(&self) -> &Arc<PoolStats> {
        &self.stats
    }

    /// Queues `f` to run on a worker before `deadline`; never blocks.
    pub fn submit<T, F>(&self, deadline: Duration, f: F) -> Result<JobHandle<T>, SubmitError>
    where
        T: Send + 'static,
        F: FnOnce(&JobContext<'_>) -> T + Send + 'static,
    {
        let tx = self.tx.as_ref().ok_or(SubmitError::Closed)?;
        let capacity = self.config.workers + self.config.queue;
        let admitted =
            self.stats
                .in_flight
                .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                    (n < capacity).then_some(n + 1)
                });
        if admitted.is_err() {
            self.stats.rejected.fetch_add(1, Ordering::Relaxed);
            return Err(SubmitError::QueueFull);
        }
        let (done_tx, done_rx) = oneshot::channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let now = Instant::now();
        let deadline_at = now + deadline;
        let stats = self.stats.clone();
        let task: Task = Box::new(move |ctx: &JobContext<'_>| {
            let result = catch_unwind(AssertUnwindSafe(|| f(ctx))).map_err(|p| panic_message(&p));
            // Free the worker and the slot before answering, so what the caller sees next (its
            // next request, a metrics scrape) already counts this job as done.
            stats.busy.fetch_sub(1, Ordering::AcqRel);
            stats.in_flight.fetch_sub(1, Ordering::AcqRel);
            let _ = done_tx.send(result);
        });
        let job = Job {
            task,
            cancel: cancel.clone(),
            enqueued: now,
            deadline: deadline_at,
        };
        // Count before sending so a fast worker never decrements below zero.
        self.stats.queued.fetch_add(1, Ordering::Relaxed);
        match tx.send(job) {
            Ok(()) => Ok(JobHandle {
                rx: done_rx,
                cancel,
                deadline: deadline_at,
                stats: self.stats.clone(),
            }),
            Err(_) => {
                self.stats.queued.fetch_sub(1, Ordering::Relaxed);
                self.stats.in_flight.fetch_sub(1, Ordering::AcqRel);
                Err(SubmitError::Closed)
            }
        }
    }

    /// Closes the queue and waits up to `grace` for the workers to finish what is queued.
    /// Returns whether every worker exited in time.
    pub fn shutdown(mut self, grace: Duration) -> bool {
        self.tx = None;
        let end = Instant::now() + grace;
        while Instant::now() < end {
            if self.workers.iter().all(|w| w.is_finished()) {
                for w in self.workers.drain(..) {
                    let _ = w.join();
                }
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        // Closing the channel lets idle workers exit; running ones finish their job first.
        self.tx = None;
    }
}

fn worker_loop(rx: &Receiver<Job>, stats: &PoolStats) {
    while let Ok(job) = rx.recv() {
        stats.queued.fetch_sub(1, Ordering::Relaxed);
        let started = Instant::now();
        if started >= job.deadline || job.cancel.load(Ordering::Relaxed) {
            // Dropping the task drops its sender: the waiter already answered 504.
            stats.in_flight.fetch_sub(1, Ordering::AcqRel);
            continue;
        }
        stats.busy.fetch_add(1, Ordering::AcqRel);
        let ctx = JobContext {
            stop: Stop::new(&job.cancel),
            queued: started - job.enqueued,
            deadline: job.deadline,
        };
        // The task decrements `busy` itself, just before it sends its result.
        (job.task)(&ctx);
    }
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

/// The caller's side of a queued job.
pub struct JobHandle<T> {
    rx: oneshot::Receiver<Result<T, String>>,
    cancel: Arc<AtomicBool>,
    deadline: Instant,
    stats: Arc<PoolStats>,
}

impl<T> JobHandle<T> {
    /// Waits for the job's value until its deadline; past it, raises the stop flag and returns
    /// [`JobError::DeadlineExceeded`].
    pub async fn wait(mut self) -> Result<T, JobError> {
        let deadline = tokio::time::Instant::from_std(self.deadline);
        let outcome = tokio::time::timeout_at(deadline, &mut self.rx).await;
        match outcome {
            Ok(Ok(Ok(v))) => {
                self.stats.completed.fetch_add(1, Ordering::Relaxed);
                Ok(v)
            }
            Ok(Ok(Err(msg))) => {
                self.stats.panicked.fetch_add(1, Ordering::Relaxed);
                Err(JobError::Panicked(msg))
            }
            // Sender dropped without a value: the worker skipped it as expired.
            Ok(Err(_)) | Err(_) => {
                self.cancel.store(true, Ordering::Relaxed);
                self.stats.timed_out.fetch_add(1, Ordering::Relaxed);
                Err(JobError::DeadlineExceeded)
            }
        }
    }
}

impl<T> Drop for JobHandle<T> {
    fn drop(&mut self) {
        // A caller that goes away (client disconnected) cancels its job.
        self.cancel.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap()
    }

    #[test]
    fn runs_jobs_and_returns_values() {
        let pool = Pool::new(PoolConfig {
            workers: 2,
            queue: 4,
        });
        let h = pool.submit(Duration::from_secs(5), |_| 6 * 7).unwrap();
        assert_eq!(rt().block_on(h.wait()), Ok(42));
        assert!(pool.shutdown(Duration::from_secs(1)));
    }

    #[test]
    fn panics_are_caught_and_the_worker_lives_on() {
        let pool = Pool::new(PoolConfig {
            workers: 1,
            queue: 2,
        });
        let h = pool
            .submit(Duration::from_secs(5), |_| -> u32 { panic!("boom") })
            .unwrap();
        assert_eq!(
            rt().block_on(h.wait()),
            Err(JobError::Panicked("boom".into()))
        );
        let h = pool.submit(Duration::from_secs(5), |_| 1u32).unwrap();
        assert_eq!(rt().block_on(h.wait()), Ok(1));
        assert_eq!(pool.stats().panicked.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn full_queue_is_refused_at_once() {
        let pool = Pool::new(PoolConfig {
            workers: 1,
            queue: 1,
        });
        let gate = Arc::new(AtomicBool::new(false));
        let g = gate.clone();
        let running = pool
            .submit(Duration::from_secs(5), move |_| {
                while !g.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(1));
                }
            })
            .unwrap();
        // Wait until the worker has taken the first job off the queue.
        while pool.stats().busy.load(Ordering::Relaxed) == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        let queued = pool.submit(Duration::from_secs(5), |_| ()).unwrap();
        assert_eq!(
            pool.submit(Duration::from_secs(5), |_| ()).err(),
            Some(SubmitError::QueueFull)
        );
        gate.store(true, Ordering::Relaxed);
        let rt = rt();
        assert!(rt.block_on(running.wait()).is_ok() && rt.block_on(queued.wait()).is_ok());
        assert_eq!(pool.stats().rejected.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn deadline_cancels_cooperatively() {
        let pool = Pool::new(PoolConfig {
            workers: 1,
            queue: 1,
        });
        let h = pool
            .submit(Duration::from_millis(30), |ctx| {
                let t = Instant::now();
                while ctx.stop.check().is_ok() && t.elapsed() < Duration::from_secs(10) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                t.elapsed()
            })
            .unwrap();
        assert_eq!(rt().block_on(h.wait()), Err(JobError::DeadlineExceeded));
        // The worker is free again well before the 10 s the job would have taken.
        let h = pool.submit(Duration::from_secs(5), |_| 3).unwrap();
        assert_eq!(rt().block_on(h.wait()), Ok(3));
    }
}
