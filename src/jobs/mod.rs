//! The worker pool that runs CPU kernels off the async runtime.
//!
//! - A fixed number of OS threads (`workers`) take jobs from one queue that admits at most
//!   `queue` jobs waiting beyond the running ones. Each worker computes on a rayon pool of its
//!   own (as many threads as cores, the worker's thread one of them): a job's parallel kernels
//!   start on the thread that decoded their input and never wait on another job's work.
//!   [`Pool::submit`] never blocks: when the pool is full it answers [`SubmitError::QueueFull`]
//!   at once (the HTTP layer says 503 with `Retry-After`).
//! - Every job has a deadline. [`JobHandle::wait`] returns [`JobError::DeadlineExceeded`] when it
//!   passes and raises the job's stop flag; the kernel sees it through
//!   [`Stop`](crate::kernels::Stop) and returns early, so the worker is freed. A job whose deadline
//!   passed while it was still queued is skipped without running.
//! - A panicking job is caught with `catch_unwind`: the caller gets [`JobError::Panicked`] and the
//!   worker thread carries on with the next job.
//! - [`PoolStats`] counts queue depth, busy workers, completed, rejected, timed-out and panicked
//!   jobs for the metrics endpoint.
//!
//! - A [`MemoryBudget`] bounds the sum of the estimated peak memory of the running jobs: a job
//!   takes its estimate from the budget before it computes ([`MemoryBudget::acquire`]) and gives
//!   it back when its grant drops; a job that does not fit waits for running ones to finish.
//!
//! Dropping the pool closes the queue; workers finish what is queued and exit.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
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
    /// The pool's memory budget.
    pub memory: &'a MemoryBudget,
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
    memory: Arc<MemoryBudget>,
}

impl Pool {
    /// Starts `config.workers` threads (at least one), without a memory budget.
    pub fn new(config: PoolConfig) -> Self {
        Self::with_memory(config, u64::MAX)
    }

    /// Starts `config.workers` threads (at least one) sharing a budget of `max_memory` bytes of
    /// estimated job memory.
    pub fn with_memory(config: PoolConfig, max_memory: u64) -> Self {
        let config = PoolConfig {
            workers: config.workers.max(1),
            queue: config.queue,
        };
        // Admission is counted in `in_flight` (queued + running <= workers + queue), so a worker
        // that has just answered and not yet gone back to the channel still frees its slot.
        let (tx, rx) = unbounded::<Job>();
        let stats = Arc::new(PoolStats::default());
        let memory = Arc::new(MemoryBudget::new(max_memory));
        let workers = (0..config.workers)
            .map(|i| {
                let rx = rx.clone();
                let stats = stats.clone();
                let memory = memory.clone();
                std::thread::Builder::new()
                    .name(format!("fovea-worker-{i}"))
                    .spawn(move || worker_loop(&rx, &stats, &memory))
                    .expect("spawn worker thread")
            })
            .collect();
        Self {
            tx: Some(tx),
            workers,
            stats,
            config,
            memory,
        }
    }

    /// The memory budget shared by the running jobs.
    pub fn memory(&self) -> &Arc<MemoryBudget> {
        &self.memory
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

/// The compute pool of one worker: as many threads as the machine has cores, the worker's own
/// thread among them (index 0), so a job's kernels split their work between the thread that
/// decoded the input (its caches hot) and the pool's other threads, with no hand-off to a
/// sleeping thread and no wait on the caller's side (the model of OpenCV's `parallel_for_`).
/// Each worker has a pool of its own, so a worker waiting on its stolen half never picks up
/// another job's work. `None` (running on the global pool, as code outside a job does) when the
/// pool cannot be built.
fn worker_compute_pool() -> Option<rayon::ThreadPool> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .use_current_thread()
        .thread_name(|i| format!("fovea-compute-{i}"))
        .build()
        .ok()
}

fn worker_loop(rx: &Receiver<Job>, stats: &PoolStats, memory: &MemoryBudget) {
    // Kept for the worker's life; dropping it at exit stops its other threads.
    let _compute = worker_compute_pool();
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
            memory,
        };
        // The task decrements `busy` itself, just before it sends its result.
        (job.task)(&ctx);
    }
}

/// Why a job got no share of the memory budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BudgetError {
    /// The job alone needs more than the whole budget.
    #[error("the job needs more than the whole memory budget")]
    TooLarge,
    /// The running jobs did not free enough before the wait ended.
    #[error("the memory budget stayed full")]
    Busy,
    /// The job was cancelled (deadline or client gone) while it waited.
    #[error("cancelled while waiting for memory")]
    Cancelled,
}

/// A budget of bytes shared by running jobs: each takes its estimated peak before it computes
/// and gives it back when its [`MemoryGrant`] drops. Waiters are served in no particular order;
/// a small job may pass a large one that does not fit yet.
#[derive(Debug)]
pub struct MemoryBudget {
    limit: u64,
    used: Mutex<u64>,
    freed: Condvar,
    /// Jobs waiting for memory now.
    pub waiting: AtomicUsize,
    /// Jobs that gave up waiting (answered 503).
    pub refused: AtomicU64,
}

impl MemoryBudget {
    /// A budget of `limit` bytes (`u64::MAX`: unlimited).
    pub fn new(limit: u64) -> Self {
        Self {
            limit,
            used: Mutex::new(0),
            freed: Condvar::new(),
            waiting: AtomicUsize::new(0),
            refused: AtomicU64::new(0),
        }
    }

    /// The budget in bytes.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// Bytes held by running jobs now.
    pub fn used(&self) -> u64 {
        *self.used.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Takes `bytes` from the budget, waiting until running jobs give enough back, at most
    /// until `until`; gives up early when `stop` is raised.
    pub fn acquire(
        &self,
        bytes: u64,
        until: Instant,
        stop: Stop<'_>,
    ) -> Result<MemoryGrant<'_>, BudgetError> {
        if bytes > self.limit {
            return Err(BudgetError::TooLarge);
        }
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        if self.limit - *used < bytes {
            self.waiting.fetch_add(1, Ordering::Relaxed);
            let outcome = loop {
                if stop.check().is_err() {
                    break Err(BudgetError::Cancelled);
                }
                let now = Instant::now();
                if now >= until {
                    break Err(BudgetError::Busy);
                }
                // Wake at least every 50 ms to see the stop flag.
                let slice = (until - now).min(Duration::from_millis(50));
                used = self
                    .freed
                    .wait_timeout(used, slice)
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
                if self.limit - *used >= bytes {
                    break Ok(());
                }
            };
            self.waiting.fetch_sub(1, Ordering::Relaxed);
            if let Err(e) = outcome {
                if e == BudgetError::Busy {
                    self.refused.fetch_add(1, Ordering::Relaxed);
                }
                return Err(e);
            }
        }
        *used += bytes;
        Ok(MemoryGrant {
            budget: self,
            bytes,
        })
    }
}

/// A running job's share of the [`MemoryBudget`], given back on drop.
#[derive(Debug)]
pub struct MemoryGrant<'a> {
    budget: &'a MemoryBudget,
    bytes: u64,
}

impl Drop for MemoryGrant<'_> {
    fn drop(&mut self) {
        let mut used = self.budget.used.lock().unwrap_or_else(|e| e.into_inner());
        *used = used.saturating_sub(self.bytes);
        drop(used);
        self.budget.freed.notify_all();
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
    fn a_job_computes_on_its_workers_own_pool_from_the_workers_thread() {
        use rayon::prelude::*;
        let pool = Pool::new(PoolConfig {
            workers: 2,
            queue: 4,
        });
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let handles: Vec<_> = (0..4)
            .map(|_| {
                pool.submit(Duration::from_secs(5), |_| {
                    let worker = std::thread::current().id();
                    // The parallel work runs on this pool: the worker's thread is index 0 and
                    // takes part (a `join`'s first half runs on the caller's thread).
                    let sum: u64 = (0..100_000u64).into_par_iter().map(|v| v % 7).sum();
                    let (first, _) = rayon::join(|| std::thread::current().id(), || ());
                    (
                        rayon::current_thread_index(),
                        rayon::current_num_threads(),
                        first == worker,
                        sum,
                    )
                })
                .unwrap()
            })
            .collect();
        let want: u64 = (0..100_000u64).map(|v| v % 7).sum();
        for h in handles {
            assert_eq!(rt().block_on(h.wait()), Ok((Some(0), cores, true, want)));
        }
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
        // A panic in the job's parallel work (on whichever thread of the pool) reaches it too.
        let h = pool
            .submit(Duration::from_secs(5), |_| -> u32 {
                rayon::join(|| (), || panic!("in the pool"));
                0
            })
            .unwrap();
        assert_eq!(
            rt().block_on(h.wait()),
            Err(JobError::Panicked("in the pool".into()))
        );
        let h = pool.submit(Duration::from_secs(5), |_| 1u32).unwrap();
        assert_eq!(rt().block_on(h.wait()), Ok(1));
        assert_eq!(pool.stats().panicked.load(Ordering::Relaxed), 2);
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

    #[test]
    fn memory_budget_makes_jobs_wait_and_refuses_past_the_wait() {
        let budget = Arc::new(MemoryBudget::new(100));
        let flag = AtomicBool::new(false);
        let stop = Stop::new(&flag);
        let far = Instant::now() + Duration::from_secs(5);
        assert_eq!(
            budget.acquire(101, far, stop).err(),
            Some(BudgetError::TooLarge)
        );
        let a = budget.acquire(60, far, stop).unwrap();
        assert_eq!(budget.used(), 60);
        // 50 more do not fit: a short wait ends refused.
        let soon = Instant::now() + Duration::from_millis(30);
        assert_eq!(
            budget.acquire(50, soon, stop).err(),
            Some(BudgetError::Busy)
        );
        // Another thread waits until `a` is given back.
        let b2 = budget.clone();
        let waiter = std::thread::spawn(move || {
            let flag = AtomicBool::new(false);
            let g = b2.acquire(
                50,
                Instant::now() + Duration::from_secs(5),
                Stop::new(&flag),
            );
            (g.is_ok(), b2.used())
        });
        while budget.waiting.load(Ordering::Relaxed) == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        drop(a);
        assert_eq!(waiter.join().unwrap(), (true, 50));
        assert_eq!(budget.used(), 0);
        assert_eq!(budget.refused.load(Ordering::Relaxed), 1);
    }
}
