//! Job states that survive a restart of the API: an append-only JSONL log (one whole record per
//! line, fsync'd per batch), replayed into memory at start. The last record of a job wins.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use imaginarium_indexer::store::{durable, write_atomic};
use imaginarium_shared::job::{JobKind, JobState};
use imaginarium_workers::queue::JobEvent;
use serde::{Deserialize, Serialize};

pub const STATE_FILE: &str = "jobs.jsonl";

/// A job's state as the log keeps it and `GET /v1/jobs/{id}` answers it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobRecord {
    pub job_id: String,
    /// `None` (written `""`) for jobs the API only heard of through events.
    #[serde(with = "kind_or_empty")]
    #[schema(schema_with = super::contract::job_kind_schema, required = true)]
    pub kind: Option<JobKind>,
    #[schema(schema_with = super::contract::job_state_schema)]
    pub state: JobState,
    pub attempt: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The job's output folder, relative to the dataset root.
    pub output: String,
    pub updated_unix_ms: u64,
}

fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// A record's kind as the log has always written it: the kind's name, or `""` when unknown.
mod kind_or_empty {
    use imaginarium_shared::job::JobKind;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(kind: &Option<JobKind>, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(kind.map(JobKind::name).unwrap_or(""))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<JobKind>, D::Error> {
        let name = String::deserialize(d)?;
        if name.is_empty() {
            return Ok(None);
        }
        serde_json::from_value(serde_json::Value::String(name))
            .map(Some)
            .map_err(serde::de::Error::custom)
    }
}

/// A log shorter than this is never compacted.
const COMPACT_MIN_LINES: usize = 1000;

/// The table a log's bytes describe (the last whole record of each job wins), and how many lines
/// it had.
fn replay(path: &Path, bytes: &[u8]) -> (HashMap<String, JobRecord>, usize) {
    let mut jobs = HashMap::new();
    let mut lines = 0;
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        lines += 1;
        match serde_json::from_slice::<JobRecord>(line) {
            Ok(r) => {
                jobs.insert(r.job_id.clone(), r);
            }
            Err(e) => tracing::warn!("{}:{}: skipped ({e})", path.display(), i + 1),
        }
    }
    (jobs, lines)
}

/// Rewrites the log as one record per job, atomically and durably.
fn compact(path: &Path, jobs: &HashMap<String, JobRecord>) -> std::io::Result<()> {
    let mut records: Vec<&JobRecord> = jobs.values().collect();
    records.sort_by(|a, b| a.job_id.cmp(&b.job_id));
    let mut text = Vec::new();
    for r in records {
        serde_json::to_writer(&mut text, r).map_err(std::io::Error::other)?;
        text.push(b'\n');
    }
    write_atomic(path, &text).map_err(std::io::Error::other)
}

pub struct JobStore {
    path: PathBuf,
    log: Mutex<File>,
    jobs: Mutex<HashMap<String, JobRecord>>,
}

impl JobStore {
    /// Opens (or creates) the log in `dir` and replays it. Any line that is not a whole record —
    /// a torn tail left by a crash mid-write, cut anywhere, even inside a UTF-8 character — is
    /// skipped with a warning. When the log holds many more lines than jobs it is compacted first
    /// (one record per job, written aside, fsync'd and renamed over it), so start-up does not
    /// replay every event ever written.
    pub fn open(dir: &Path) -> std::io::Result<JobStore> {
        durable::create_dir_all(dir)?;
        let path = dir.join(STATE_FILE);
        let (jobs, lines) = match std::fs::read(&path) {
            Ok(bytes) => replay(&path, &bytes),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (HashMap::new(), 0),
            Err(e) => return Err(e),
        };
        if lines > COMPACT_MIN_LINES && lines > 2 * jobs.len() {
            compact(&path, &jobs)?;
            tracing::info!(
                "{}: compacted {lines} lines into {} records",
                path.display(),
                jobs.len()
            );
        }
        let created = !path.exists();
        let mut log = OpenOptions::new().create(true).append(true).open(&path)?;
        if created {
            durable::sync_parent(&path)?;
        }
        // After a torn line, start the next record on a line of its own.
        let len = log.metadata()?.len();
        if len > 0 {
            let mut last = [0u8; 1];
            let mut reader = File::open(&path)?;
            reader.seek(SeekFrom::Start(len - 1))?;
            reader.read_exact(&mut last)?;
            if last[0] != b'\n' {
                log.write_all(b"\n")?;
            }
        }
        Ok(JobStore {
            path,
            log: Mutex::new(log),
            jobs: Mutex::new(jobs),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> usize {
        self.jobs.lock().map(|j| j.len()).unwrap_or(0)
    }

    pub fn get(&self, job_id: &str) -> Option<JobRecord> {
        self.jobs.lock().ok()?.get(job_id).cloned()
    }

    /// Appends records durably (one fsync for the batch), then makes them visible.
    pub fn put(&self, records: Vec<JobRecord>) -> std::io::Result<()> {
        if records.is_empty() {
            return Ok(());
        }
        let mut text = String::new();
        for r in &records {
            text.push_str(&serde_json::to_string(r).map_err(std::io::Error::other)?);
            text.push('\n');
        }
        {
            let mut log = self
                .log
                .lock()
                .map_err(|_| std::io::Error::other("state log poisoned"))?;
            log.write_all(text.as_bytes())?;
            log.sync_data()?;
        }
        let mut jobs = self
            .jobs
            .lock()
            .map_err(|_| std::io::Error::other("job table poisoned"))?;
        for r in records {
            jobs.insert(r.job_id.clone(), r);
        }
        Ok(())
    }

    /// Records for newly submitted jobs (already known ones keep their state).
    pub fn queued(&self, jobs: &[(String, JobKind, String)]) -> std::io::Result<()> {
        let known: Vec<bool> = {
            let table = self
                .jobs
                .lock()
                .map_err(|_| std::io::Error::other("job table poisoned"))?;
            jobs.iter().map(|(id, ..)| table.contains_key(id)).collect()
        };
        let now = now_ms();
        self.put(
            jobs.iter()
                .zip(known)
                .filter(|(_, k)| !k)
                .map(|((id, kind, output), _)| JobRecord {
                    job_id: id.clone(),
                    kind: Some(*kind),
                    state: JobState::Queued,
                    attempt: 0,
                    error: None,
                    output: output.clone(),
                    updated_unix_ms: now,
                })
                .collect(),
        )
    }

    /// Applies workers' events in one durable batch.
    pub fn apply(&self, events: &[JobEvent]) -> std::io::Result<()> {
        let now = now_ms();
        let records: Vec<JobRecord> = {
            let table = self
                .jobs
                .lock()
                .map_err(|_| std::io::Error::other("job table poisoned"))?;
            let mut latest: HashMap<&str, JobRecord> = HashMap::new();
            for e in events {
                let current = latest
                    .get(e.job_id.as_str())
                    .cloned()
                    .or_else(|| table.get(&e.job_id).cloned());
                // An event never moves a job backwards (a late `retrying` after `done`).
                if current.as_ref().is_some_and(|c| c.state > e.state) {
                    continue;
                }
                let base = current.unwrap_or_else(|| JobRecord {
                    job_id: e.job_id.clone(),
                    kind: None,
                    state: e.state,
                    attempt: 0,
                    error: None,
                    output: String::new(),
                    updated_unix_ms: now,
                });
                latest.insert(
                    e.job_id.as_str(),
                    JobRecord {
                        state: e.state,
                        attempt: e.attempt,
                        error: e.error.clone(),
                        updated_unix_ms: now,
                        ..base
                    },
                );
            }
            latest.into_values().collect()
        };
        self.put(records)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_survive_a_restart_and_never_go_backwards() {
        let tmp = tempfile::tempdir().unwrap();
        {
            let s = JobStore::open(tmp.path()).unwrap();
            s.queued(&[("a".into(), JobKind::Generate, "scenes".into())]).unwrap();
            s.queued(&[("b".into(), JobKind::Generate, "scenes".into())]).unwrap();
            let ev = |id: &str, state: JobState| JobEvent {
                job_id: id.into(),
                state,
                attempt: 1,
                error: (state != JobState::Done).then(|| "boom".to_string()),
            };
            s.apply(&[
                ev("a", JobState::Retrying),
                ev("a", JobState::Done),
                ev("a", JobState::Retrying),
                ev("b", JobState::Failed),
            ])
            .unwrap();
        }
        // A torn line at the end, as a crash mid-write leaves it.
        let mut f = OpenOptions::new()
            .append(true)
            .open(tmp.path().join(STATE_FILE))
            .unwrap();
        f.write_all(b"{\"job_id\":\"c\",\"ki").unwrap();
        drop(f);
        let s = JobStore::open(tmp.path()).unwrap();
        assert_eq!(s.get("a").unwrap().state, JobState::Done);
        assert_eq!(s.get("a").unwrap().output, "scenes");
        assert_eq!(s.get("b").unwrap().state, JobState::Failed);
        assert_eq!(s.get("b").unwrap().error.as_deref(), Some("boom"));
        assert!(s.get("c").is_none());
        s.queued(&[("d".into(), JobKind::Generate, "scenes".into())]).unwrap();
        // Resubmitting a known job keeps its state.
        s.queued(&[("a".into(), JobKind::Generate, "scenes".into())]).unwrap();
        assert_eq!(s.get("a").unwrap().state, JobState::Done);
        drop(s);
        let s = JobStore::open(tmp.path()).unwrap();
        assert_eq!(
            s.get("d").unwrap().state,
            JobState::Queued,
            "a record written after a torn line"
        );
        assert_eq!(s.get("a").unwrap().state, JobState::Done);
    }

    /// Regression: a log whose torn last line ended inside a UTF-8 character stopped the API from
    /// starting.
    #[test]
    fn a_tail_torn_inside_a_character_is_skipped() {
        let tmp = tempfile::tempdir().unwrap();
        {
            let s = JobStore::open(tmp.path()).unwrap();
            s.queued(&[("a".into(), JobKind::Generate, "scènes".into())]).unwrap();
        }
        let mut bytes = std::fs::read(tmp.path().join(STATE_FILE)).unwrap();
        let record = bytes.clone();
        let cut = record.iter().position(|&b| b == 0xC3).unwrap() + 1;
        bytes.extend_from_slice(&record[..cut]);
        std::fs::write(tmp.path().join(STATE_FILE), &bytes).unwrap();
        let s = JobStore::open(tmp.path()).unwrap();
        assert_eq!(s.get("a").unwrap().output, "scènes");
    }

    /// The log's record shape is a contract with logs written before the states were typed.
    #[test]
    fn records_read_and_write_the_logged_shape() {
        let line = r#"{"job_id":"x","kind":"","state":"retrying","attempt":2,"output":"o","updated_unix_ms":5}"#;
        let r: JobRecord = serde_json::from_str(line).unwrap();
        assert_eq!((r.kind, r.state), (None, JobState::Retrying));
        assert_eq!(serde_json::to_string(&r).unwrap(), line);
        let shard = JobRecord {
            kind: Some(JobKind::IndexShard),
            ..r
        };
        assert!(
            serde_json::to_string(&shard)
                .unwrap()
                .contains(r#""kind":"index_shard""#)
        );
        assert!(serde_json::from_str::<JobRecord>(&line.replace(r#""kind":"""#, r#""kind":"bake""#)).is_err());
    }

    #[test]
    fn a_long_log_is_compacted_at_start() {
        let tmp = tempfile::tempdir().unwrap();
        {
            let s = JobStore::open(tmp.path()).unwrap();
            s.queued(&[("a".into(), JobKind::Generate, "scenes".into())]).unwrap();
            let ev = |state: JobState| JobEvent {
                job_id: "a".into(),
                state,
                attempt: 1,
                error: None,
            };
            for _ in 0..1500 {
                s.apply(&[ev(JobState::Retrying)]).unwrap();
            }
            s.apply(&[ev(JobState::Done)]).unwrap();
        }
        let lines = |dir: &Path| std::fs::read_to_string(dir.join(STATE_FILE)).unwrap().lines().count();
        assert_eq!(lines(tmp.path()), 1502);
        let s = JobStore::open(tmp.path()).unwrap();
        assert_eq!(s.get("a").unwrap().state, JobState::Done);
        assert_eq!(lines(tmp.path()), 1, "one record per job after compaction");
        s.queued(&[("b".into(), JobKind::Generate, "scenes".into())]).unwrap();
        drop(s);
        let s = JobStore::open(tmp.path()).unwrap();
        assert_eq!(
            (s.get("a").unwrap().state, s.get("b").unwrap().state),
            (JobState::Done, JobState::Queued)
        );
    }

    /// Runs `case` with one seeded generator for at least 20 cases and `IMAGINARIUM_FUZZ_SECS`
    /// (half a second unless told); `IMAGINARIUM_FUZZ_SEED` reproduces a failure.
    fn run_cases(label: &str, mut case: impl FnMut(&mut rand_chacha::ChaCha8Rng, u32)) {
        use rand::SeedableRng;
        let var = |name: &str| std::env::var(name).ok();
        let secs: f64 = var("IMAGINARIUM_FUZZ_SECS").and_then(|v| v.parse().ok()).unwrap_or(0.5);
        let seed: u64 = var("IMAGINARIUM_FUZZ_SEED").and_then(|v| v.parse().ok()).unwrap_or(1);
        let (budget, mut rng) = (
            std::time::Duration::from_secs_f64(secs),
            rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        );
        let start = std::time::Instant::now();
        let mut cases = 0u32;
        while cases < 20 || start.elapsed() < budget {
            cases += 1;
            case(&mut rng, cases);
        }
        println!("{label}: {cases} cases");
    }

    /// Writes `next` to the open store, restarts it, and checks it holds `expected` and `next`.
    fn assert_next_record_survives(
        dir: &Path,
        store: JobStore,
        mut expected: HashMap<String, JobRecord>,
        next: JobRecord,
        case: u32,
    ) {
        store.put(vec![next.clone()]).unwrap();
        drop(store);
        expected.insert(next.job_id.clone(), next);
        let store = JobStore::open(dir).unwrap();
        assert_eq!(table(&store), expected, "case {case}: after a restart");
    }

    /// A record from a small set of jobs, so that jobs repeat and the last record must win, with
    /// errors in several scripts, so that cuts land inside multi-byte characters.
    fn random_record(rng: &mut impl rand::Rng, serial: u64) -> JobRecord {
        const ERRORS: [&str; 4] = ["boom", "scène « manquante »", "深度图尺寸错误", "🙃 torn"];
        const KINDS: [Option<JobKind>; 3] = [None, Some(JobKind::Generate), Some(JobKind::IndexShard)];
        JobRecord {
            job_id: format!("job-{}", rng.random_range(0..12)),
            kind: KINDS[rng.random_range(0..KINDS.len())],
            state: JobState::ALL[rng.random_range(0..JobState::ALL.len())],
            attempt: rng.random_range(0..5),
            error: rng
                .random_bool(0.5)
                .then(|| ERRORS[rng.random_range(0..ERRORS.len())].to_string()),
            output: format!("out/{}", rng.random_range(0..3)),
            updated_unix_ms: serial,
        }
    }

    fn table(store: &JobStore) -> HashMap<String, JobRecord> {
        store.jobs.lock().unwrap().clone()
    }

    /// A crash can cut the log at any byte. Property: the store opens, holds exactly the last
    /// whole record of each job before the cut, and a record written after reopening survives the
    /// next restart next to them — with logs long enough to be compacted now and then.
    #[test]
    fn a_log_cut_at_any_byte_keeps_every_whole_record() {
        use rand::Rng;
        run_cases("state log cut", |rng, case| {
            let count = if rng.random_ratio(1, 20) {
                rng.random_range(COMPACT_MIN_LINES..COMPACT_MIN_LINES + 300)
            } else {
                rng.random_range(1..40)
            };
            let mut bytes = Vec::new();
            let mut lines = Vec::new();
            for serial in 0..count as u64 {
                let record = random_record(rng, serial);
                bytes.extend_from_slice(serde_json::to_string(&record).unwrap().as_bytes());
                lines.push((bytes.len(), record));
                bytes.push(b'\n');
            }
            let cut = rng.random_range(0..=bytes.len());
            let mut expected = HashMap::new();
            for (_, record) in lines.into_iter().filter(|(end, _)| *end <= cut) {
                expected.insert(record.job_id.clone(), record);
            }
            let tmp = tempfile::tempdir().unwrap();
            std::fs::write(tmp.path().join(STATE_FILE), &bytes[..cut]).unwrap();
            let store = JobStore::open(tmp.path()).unwrap();
            assert_eq!(
                table(&store),
                expected,
                "case {case}: log cut at byte {cut} of {}",
                bytes.len()
            );
            let after = JobRecord {
                job_id: "written-after-the-cut".into(),
                ..random_record(rng, u64::MAX)
            };
            assert_next_record_survives(tmp.path(), store, expected, after, case);
        });
    }

    /// Any damage to the log — flipped bits, stray bytes, bytes that are not UTF-8, lost or extra
    /// line breaks, repeated or missing stretches. Property: the store still opens, a compaction
    /// keeps the table it replayed, and what is written next survives a restart unchanged.
    #[test]
    fn a_damaged_log_still_opens_and_keeps_what_is_written_next() {
        use rand::Rng;
        run_cases("state log damage", |rng, case| {
            let count = if rng.random_ratio(1, 20) {
                COMPACT_MIN_LINES + 50
            } else {
                rng.random_range(0..30)
            };
            let mut bytes = Vec::new();
            for serial in 0..count as u64 {
                bytes.extend_from_slice(serde_json::to_string(&random_record(rng, serial)).unwrap().as_bytes());
                bytes.push(b'\n');
            }
            for _ in 0..rng.random_range(1..8) {
                let at = rng.random_range(0..=bytes.len());
                match rng.random_range(0..6) {
                    0 if at < bytes.len() => bytes[at] ^= 1 << rng.random_range(0..8),
                    1 => bytes.insert(at, rng.random()),
                    2 => bytes.insert(at, b'\n'),
                    3 => bytes.splice(at..at, [0xFF, 0xC3, 0x00]).for_each(drop),
                    4 => {
                        let end = (at + rng.random_range(1..64)).min(bytes.len());
                        bytes.drain(at..end);
                    }
                    _ => {
                        let end = (at + rng.random_range(1..64)).min(bytes.len());
                        let stretch = bytes[at..end].to_vec();
                        bytes.splice(at..at, stretch);
                    }
                }
            }
            let tmp = tempfile::tempdir().unwrap();
            std::fs::write(tmp.path().join(STATE_FILE), &bytes).unwrap();
            let expected = table(&JobStore::open(tmp.path()).unwrap());
            // Opened twice: the first open may have compacted the log; the second reads that.
            let store = JobStore::open(tmp.path()).unwrap();
            assert_eq!(table(&store), expected, "case {case}: a compaction changed the table");
            assert_next_record_survives(tmp.path(), store, expected, random_record(rng, u64::MAX), case);
        });
    }
}
