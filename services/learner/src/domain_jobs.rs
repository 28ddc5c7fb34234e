//! The learner's second job: a new domain's GC-RL training, asked for by the store owner over
//! `domain-train` ([`gdgr_msg::DomainTrainRequest`] -> [`gdgr_msg::DomainTrainStatus`]).
//!
//! One job at a time, on a thread (the process keeps beating and keeps its other job: standby,
//! or a `--run` training). Every request is answered at once with the state of the job it
//! names: a new job is checked (its folder's `job.json` must be the request's job: same id,
//! domain and budget; its map must hash to its domain) and started; a running one reports its
//! updates; a finished one `done` (its policy in `<dir>/out/`) or `failed` with the error; a
//! request while another job runs is `busy`; a bad or stale one `refused` with the reason.
//! The request is idempotent, so an adapter that crashed and restarted picks the job up where it
//! is (or, after a learner restart, the job starts again: a result already in the folder is
//! reused).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Result;
use gdgr_adapt::domain::{DomainJob, read_job_result, run_domain_job};
use gdgr_msg::{DomainTrainRequest, DomainTrainStatus, Server};

/// Finished jobs remembered for their adapter's next request.
const KEEP_FINISHED: usize = 16;

/// The latest (updates, training success) a running job reported.
type Shared = Arc<Mutex<(u64, f32)>>;

struct Running {
    request: DomainTrainRequest,
    started: Instant,
    progress: Shared,
    handle: JoinHandle<std::result::Result<gdgr_adapt::JobResult, String>>,
}

struct Finished {
    request: DomainTrainRequest,
    elapsed: Duration,
    result: std::result::Result<gdgr_adapt::JobResult, String>,
}

/// The `domain-train` server and its jobs.
pub struct DomainJobs {
    server: Server<DomainTrainRequest, DomainTrainStatus>,
    running: Option<Running>,
    finished: VecDeque<Finished>,
}

fn status(
    r: &DomainTrainRequest,
    state: u8,
    updates: u64,
    elapsed: Duration,
    success: f32,
    reason: &str,
) -> DomainTrainStatus {
    DomainTrainStatus::new(
        r,
        state,
        updates,
        elapsed.as_micros() as u64,
        success,
        reason,
    )
    .expect("a status built from a validated request is valid")
}

impl DomainJobs {
    pub fn open(ep: &gdgr_msg::Endpoints<'_>) -> Result<Self> {
        Ok(Self {
            server: ep.domain_train_server()?,
            running: None,
            finished: VecDeque::new(),
        })
    }

    /// Whether a job is training.
    pub fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// Waits at most `timeout` for a request, then answers every queued one.
    pub fn wait_and_serve(&mut self, timeout: Duration) -> Result<()> {
        if let Some(req) = self.server.wait_request(timeout)? {
            self.respond(req)?;
        }
        self.serve()
    }

    /// Answers every queued request (never waits).
    pub fn serve(&mut self) -> Result<()> {
        self.reap();
        while let Some(req) = self.server.try_receive()? {
            self.respond(req)?;
        }
        Ok(())
    }

    fn respond(
        &mut self,
        req: gdgr_msg::Request<DomainTrainRequest, DomainTrainStatus>,
    ) -> Result<()> {
        let r = *req.payload();
        let s = self.answer(&r);
        if s.state == DomainTrainStatus::REFUSED || s.state == DomainTrainStatus::FAILED {
            tracing::warn!(
                domain = format!("{:016x}", r.domain_hash),
                job = format!("{:016x}", r.job_id),
                dir = r.dir(),
                state = s.state_name(),
                reason = s.reason(),
                "domain training request answered"
            );
        }
        if let Err(e) = self.server.respond(req, &s) {
            tracing::warn!(error = %e, "domain training status not delivered (adapter gone?)");
        }
        Ok(())
    }

    /// A finished thread's result, kept for the next request about its job.
    fn reap(&mut self) {
        if !self
            .running
            .as_ref()
            .is_some_and(|j| j.handle.is_finished())
        {
            return;
        }
        let j = self.running.take().expect("checked above");
        let result = j
            .handle
            .join()
            .unwrap_or_else(|_| Err("the training thread panicked (see the learner's log)".into()));
        match &result {
            Ok(r) => tracing::info!(
                job = format!("{:016x}", j.request.job_id),
                updates = r.updates,
                seconds = r.wall_secs,
                success = r.train_success_rate,
                "domain training done"
            ),
            Err(e) => {
                tracing::error!(job = format!("{:016x}", j.request.job_id), error = %e, "domain training failed")
            }
        }
        self.finished.push_back(Finished {
            request: j.request,
            elapsed: j.started.elapsed(),
            result,
        });
        while self.finished.len() > KEEP_FINISHED {
            self.finished.pop_front();
        }
    }

    /// The status of the job `r` names (starting it if it is new and valid).
    pub fn answer(&mut self, r: &DomainTrainRequest) -> DomainTrainStatus {
        self.reap();
        if let Some(j) = &self.running {
            let (updates, success) = *j.progress.lock().unwrap_or_else(|p| p.into_inner());
            if j.request == *r {
                return status(
                    r,
                    DomainTrainStatus::RUNNING,
                    updates,
                    j.started.elapsed(),
                    success,
                    "",
                );
            }
            if !self.finished.iter().any(|f| f.request == *r) {
                return status(
                    r,
                    DomainTrainStatus::BUSY,
                    0,
                    Duration::ZERO,
                    0.0,
                    &format!(
                        "training domain {:016x} (job {:016x}, {updates} of {} updates): ask again",
                        j.request.domain_hash, j.request.job_id, j.request.budget_updates
                    ),
                );
            }
        }
        if let Some(f) = self.finished.iter().rev().find(|f| f.request == *r) {
            return match &f.result {
                Ok(res) => status(
                    r,
                    DomainTrainStatus::DONE,
                    res.updates,
                    f.elapsed,
                    res.train_success_rate,
                    "",
                ),
                Err(e) => status(r, DomainTrainStatus::FAILED, 0, f.elapsed, 0.0, e),
            };
        }
        let dir = PathBuf::from(r.dir());
        if let Err(why) = check_job(r, &dir) {
            return status(r, DomainTrainStatus::REFUSED, 0, Duration::ZERO, 0.0, &why);
        }
        if let Ok(res) = read_job_result(&dir, r.job_id) {
            // trained by an earlier learner: the result is in the folder
            return status(
                r,
                DomainTrainStatus::DONE,
                res.updates,
                Duration::ZERO,
                res.train_success_rate,
                "",
            );
        }
        tracing::info!(domain = format!("{:016x}", r.domain_hash), job = format!("{:016x}", r.job_id), dir = %dir.display(), updates = r.budget_updates, transfer = r.is_transfer(), "domain training started");
        let progress: Shared = Arc::new(Mutex::new((0, 0.0)));
        let p = progress.clone();
        let handle = std::thread::Builder::new()
            .name("domain-train".into())
            .spawn(move || {
                run_domain_job(&dir, &mut |pr| {
                    *p.lock().unwrap_or_else(|e| e.into_inner()) =
                        (pr.updates, pr.train_success_rate);
                })
                .map_err(|e| format!("{e:#}"))
            });
        match handle {
            Ok(handle) => {
                self.running = Some(Running {
                    request: *r,
                    started: Instant::now(),
                    progress,
                    handle,
                });
                status(r, DomainTrainStatus::RUNNING, 0, Duration::ZERO, 0.0, "")
            }
            Err(e) => status(
                r,
                DomainTrainStatus::FAILED,
                0,
                Duration::ZERO,
                0.0,
                &format!("starting the training thread: {e}"),
            ),
        }
    }
}

/// A request's job folder must hold the job it names.
fn check_job(r: &DomainTrainRequest, dir: &Path) -> std::result::Result<(), String> {
    if !dir.is_dir() {
        return Err(format!(
            "job folder {} does not exist (a stale request?)",
            dir.display()
        ));
    }
    let (job, id) = DomainJob::read(dir).map_err(|e| format!("{e:#}"))?;
    if id != r.job_id {
        return Err(format!(
            "stale request: {} holds job {id:016x}, the request names job {:016x}",
            dir.display(),
            r.job_id
        ));
    }
    if job.domain_hash() != r.domain_hash {
        return Err(format!(
            "the job in {} is of domain {}, the request names {:016x}",
            dir.display(),
            job.domain,
            r.domain_hash
        ));
    }
    if job.updates != r.budget_updates || job.transfer != r.is_transfer() {
        return Err(format!(
            "the job in {} trains {} updates ({}), the request asks {} ({})",
            dir.display(),
            job.updates,
            if job.transfer {
                "transfer"
            } else {
                "from scratch"
            },
            r.budget_updates,
            if r.is_transfer() {
                "transfer"
            } else {
                "from scratch"
            },
        ));
    }
    Ok(())
}
