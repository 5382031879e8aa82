//! Files that grow with the run: parts, rotation, retention and a full disk.
//!
//! A growing file is a family of parts — `trajectory.csv`, `trajectory-0001.csv`, … (the same
//! naming as the MCAP recording's `run.mcap`, `run-0001.mcap`) — each a whole file of its kind
//! (a CSV part starts with its header, an interval-log part with its log header), so any part
//! can be read alone once older ones are deleted.
//!
//! * [`PartPolicy`]: when a part ends (`record.rotate_mib`, `record.rotate_s`; with retention
//!   on, a part ends at 1/32 of `record.keep_mib`, so the open parts of every family fit in
//!   half the budget);
//! * [`Retention`]: `record.keep_mib` / `record.keep_hours` over every growing family of a run
//!   directory, enforced by whichever writer rotates, deleting the oldest closed part first;
//! * [`GrowingFile`]: one family's writer. A write the disk refuses (full, quota, I/O error) is
//!   dropped and counted in [`WriteLoss`] with the loop times it covered; the part is cut back
//!   to its last whole record, and writing resumes (retried at most once a second) when space
//!   returns. It never panics and never blocks the caller for longer than one `write(2)`.

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};
use torqueloop_config::RecordSection;

/// How many parts of `keep_mib` one part may take at most (with retention on).
pub const PARTS_PER_BUDGET: u64 = 32;
/// How long a writer that the disk refused waits before it tries again.
pub const RETRY_EVERY: Duration = Duration::from_secs(1);
/// How often a writer checks `record.keep_hours` between rotations.
const AGE_CHECK_EVERY: Duration = Duration::from_secs(10);
/// Buffered bytes past which a writer hands its records to the kernel before its next flush.
const BUFFER_BYTES: usize = 64 * 1024;

/// The path of part `index` of the family whose first part is `first`: `first` itself for 0,
/// `<stem>-0001.<ext>`, … after it.
pub fn part_path(first: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return first.to_path_buf();
    }
    let (stem, ext) = stem_and_ext(first);
    let name = match ext {
        Some(ext) => format!("{stem}-{index:04}.{ext}"),
        None => format!("{stem}-{index:04}"),
    };
    first.with_file_name(name)
}

fn stem_and_ext(first: &Path) -> (String, Option<String>) {
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = first.extension().map(|e| e.to_string_lossy().into_owned());
    (stem, ext)
}

/// The index of the part named `name` in the family of `first`, if it is one.
fn part_index_of(first: &Path, name: &str) -> Option<u32> {
    let first_name = first.file_name()?.to_string_lossy();
    if name == first_name {
        return Some(0);
    }
    let (stem, ext) = stem_and_ext(first);
    let rest = name.strip_prefix(&stem)?.strip_prefix('-')?;
    let digits = match &ext {
        Some(ext) => rest.strip_suffix(ext.as_str())?.strip_suffix('.')?,
        None => rest,
    };
    if digits.len() < 4 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok().filter(|&i| i > 0)
}

/// The index of `path` in the family whose first part is `first` (same directory), if it is
/// one of its parts' names.
pub fn part_index(first: &Path, path: &Path) -> Option<u32> {
    if first.parent() != path.parent() {
        return None;
    }
    part_index_of(first, &path.file_name()?.to_string_lossy())
}

/// Every part of the family of `first` that exists, as (index, path), in index order.
pub fn all_parts(first: &Path) -> Vec<(u32, PathBuf)> {
    let dir = match first.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut out: Vec<(u32, PathBuf)> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name();
            let i = part_index_of(first, &name.to_string_lossy())?;
            Some((i, part_path(first, i)))
        })
        .collect();
    out.sort_by_key(|(i, _)| *i);
    out
}

/// The parts of the family of `first` a reader reads, in order: from the oldest that exists
/// (older ones may have been deleted by retention) up to the first one missing after it.
pub fn readable_parts(first: &Path) -> Vec<PathBuf> {
    let all = all_parts(first);
    let mut out = Vec::new();
    let mut next = None;
    for (i, path) in all {
        if next.is_some_and(|n| n != i) {
            break;
        }
        out.push(path);
        next = Some(i + 1);
    }
    out
}

/// The index of the oldest part of `first`'s family that exists (0 if none was deleted).
pub fn first_kept_index(first: &Path) -> Option<u32> {
    all_parts(first).first().map(|(i, _)| *i)
}

/// When a part of a growing file ends.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PartPolicy {
    /// Start the next part once this one holds this many bytes.
    pub rotate_bytes: Option<u64>,
    /// Start the next part once a record's loop time is this many seconds past the part's first.
    pub rotate_secs: Option<f64>,
}

impl PartPolicy {
    /// The policy of `[record]`: `rotate_mib`, `rotate_s`, and with `keep_mib` set a part of at
    /// most `keep_mib / 32`.
    pub fn of(record: &RecordSection) -> Self {
        let mib = 1024 * 1024;
        let by_keep =
            (record.keep_mib > 0).then(|| (record.keep_mib * mib / PARTS_PER_BUDGET).max(1));
        let by_size = (record.rotate_mib > 0).then(|| record.rotate_mib * mib);
        let rotate_bytes = match (by_size, by_keep) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        Self {
            rotate_bytes,
            rotate_secs: (record.rotate_s > 0).then_some(record.rotate_s as f64),
        }
    }

    /// Whether a part `bytes` long whose first record is at `started_s` ends before a record
    /// at `at_s`.
    fn due(&self, bytes: u64, started_s: Option<f64>, at_s: f64) -> bool {
        let Some(t0) = started_s else {
            return false; // a part holds at least one record
        };
        self.rotate_bytes.is_some_and(|b| bytes >= b)
            || self.rotate_secs.is_some_and(|s| at_s - t0 >= s)
    }
}

/// The growing files of a run directory `dir` (the first part of each family).
pub fn run_families(dir: &Path) -> Vec<PathBuf> {
    let mut v = vec![
        dir.join("run.mcap"),
        dir.join(crate::artifacts::TRAJECTORY_CSV),
        dir.join(crate::artifacts::CYCLES_CSV),
    ];
    v.extend(
        crate::Stage::ALL
            .iter()
            .map(|s| dir.join("latency").join(format!("{}.hlog", s.name()))),
    );
    v
}

/// What retention deleted, as one writer counted it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Deleted {
    /// Parts deleted.
    pub parts: u64,
    /// Their bytes.
    pub bytes: u64,
}

/// `record.keep_mib` / `record.keep_hours` over the growing families of a run.
///
/// The newest part of each family is never deleted (it may be open); of the others the oldest
/// (by modification time, i.e. when it was last written) goes first, while the closed parts
/// take more than `keep_bytes` less room for the open ones to grow to their full size (two
/// parts a family: an MCAP part ends at the first chunk past its limit), or a part was last
/// written longer ago than `keep_age`. So the families never take more than `keep_bytes`
/// between two rotations, and once the run has written that much they keep at least half of
/// it less one part (the open parts' room, two parts a family, stays free). Two
/// writers enforcing at once may delete one part more than needed, never one too few.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Retention {
    families: Vec<PathBuf>,
    keep_bytes: Option<u64>,
    keep_age: Option<Duration>,
    part_bytes: u64,
}

impl Retention {
    /// Retention of `[record]` over `families`, or `None` when both limits are off.
    pub fn of(record: &RecordSection, families: Vec<PathBuf>) -> Option<Self> {
        let keep_bytes = (record.keep_mib > 0).then(|| record.keep_mib * 1024 * 1024);
        let keep_age =
            (record.keep_hours > 0.0).then(|| Duration::from_secs_f64(record.keep_hours * 3600.0));
        let part_bytes = PartPolicy::of(record).rotate_bytes.unwrap_or(0);
        Self::new(families, keep_bytes, keep_age, part_bytes)
    }

    /// Retention over `families` whose parts rotate at `part_bytes`, with these limits, or
    /// `None` when both are off.
    pub fn new(
        families: Vec<PathBuf>,
        keep_bytes: Option<u64>,
        keep_age: Option<Duration>,
        part_bytes: u64,
    ) -> Option<Self> {
        (keep_bytes.is_some() || keep_age.is_some()).then_some(Self {
            families,
            keep_bytes,
            keep_age,
            part_bytes,
        })
    }

    /// The families' bytes on disk now, every part counted.
    pub fn bytes_on_disk(&self) -> u64 {
        self.families
            .iter()
            .flat_map(|f| all_parts(f))
            .filter_map(|(_, p)| std::fs::metadata(p).ok())
            .map(|m| m.len())
            .sum()
    }

    /// Deletes what the limits say must go; returns what this call deleted.
    pub fn enforce(&self) -> Deleted {
        let mut closed_bytes = 0u64;
        let mut closed: Vec<(SystemTime, u32, u64, PathBuf)> = Vec::new();
        for family in &self.families {
            let parts = all_parts(family);
            let newest = parts.last().map(|(i, _)| *i);
            for (i, path) in parts {
                let Ok(meta) = std::fs::metadata(&path) else {
                    continue;
                };
                if Some(i) != newest {
                    let mtime = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
                    closed_bytes += meta.len();
                    closed.push((mtime, i, meta.len(), path));
                }
            }
        }
        closed.sort_by_key(|c| (c.0, c.1));
        let too_old = self
            .keep_age
            .and_then(|age| SystemTime::now().checked_sub(age));
        let open_room = 2 * self.part_bytes * self.families.len() as u64;
        let mut deleted = Deleted::default();
        for (mtime, _, len, path) in closed {
            let over_budget = self
                .keep_bytes
                .is_some_and(|keep| closed_bytes > keep.saturating_sub(open_room));
            let expired = too_old.is_some_and(|limit| mtime < limit);
            if !over_budget && !expired {
                break;
            }
            // Another writer may have deleted it first: then it is gone all the same.
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    deleted.parts += 1;
                    deleted.bytes += len;
                    closed_bytes = closed_bytes.saturating_sub(len);
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    closed_bytes = closed_bytes.saturating_sub(len);
                }
                Err(_) => {}
            }
        }
        deleted
    }
}

/// Records a writer could not write (the disk refused them) and dropped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WriteLoss {
    /// Records (rows, interval lines, messages) dropped.
    pub records: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Loop time of the first record dropped (s).
    pub first_s: Option<f64>,
    /// Loop time of the last record dropped (s).
    pub last_s: Option<f64>,
    /// Separate spans of loss (writing resumed in between).
    pub episodes: u64,
    /// What the file system said the last time.
    pub last_error: Option<String>,
}

impl WriteLoss {
    /// Whether anything was lost.
    pub fn is_empty(&self) -> bool {
        self.records == 0
    }

    /// Counts `records` records of `bytes` bytes at loop times `first_s ..= last_s` as lost.
    pub fn add(&mut self, records: u64, bytes: u64, first_s: f64, last_s: f64) {
        if records == 0 {
            return;
        }
        self.records += records;
        self.bytes += bytes;
        self.first_s = Some(self.first_s.map_or(first_s, |f| f.min(first_s)));
        self.last_s = Some(self.last_s.map_or(last_s, |l| l.max(last_s)));
    }

    /// One line for a report: `1204 records (48 KiB) at t = 3.2 … 5.9 s, 1 span: No space…`.
    pub fn describe(&self, what: &str) -> String {
        let span = match (self.first_s, self.last_s) {
            (Some(a), Some(b)) => format!(" at loop time {a:.1} … {b:.1} s"),
            _ => String::new(),
        };
        let why = self
            .last_error
            .as_deref()
            .map(|e| format!(": {e}"))
            .unwrap_or_default();
        let size = if self.bytes > 0 {
            format!(" ({} KiB)", self.bytes.div_ceil(1024))
        } else {
            String::new()
        };
        format!(
            "{} {what}{size}{span}, {} span{}{why}",
            self.records,
            self.episodes,
            if self.episodes == 1 { "" } else { "s" },
        )
    }
}

/// The writer of one growing family: records (whole lines) buffered, handed to the kernel on
/// [`flush`](Self::flush) (at least once a second) or when 64 KiB are buffered, a new part
/// begun when [`PartPolicy`] says so, retention enforced at each new part, and whatever the
/// disk refuses dropped and counted (see the module docs). Memory is fixed: one buffer.
#[derive(Debug)]
pub struct GrowingFile {
    first: PathBuf,
    policy: PartPolicy,
    retention: Option<Retention>,
    header: Option<Vec<u8>>,
    index: u32,
    /// The open part, `None` while one could not be opened (a full disk).
    file: Option<File>,
    /// Whether the open part still needs its header.
    needs_header: bool,
    /// Bytes of the open part that are whole on disk.
    part_bytes: u64,
    part_started_s: Option<f64>,
    pending: Vec<u8>,
    pending_records: u64,
    pending_span: Option<(f64, f64)>,
    /// While the disk refuses: when to try again.
    retry_at: Option<Instant>,
    loss: WriteLoss,
    deleted: Deleted,
    next_age_check: Instant,
}

impl GrowingFile {
    /// Starts the family at `first` afresh: removes every part an earlier run left, creates the
    /// first part. `header` (if any) starts every part.
    pub fn create(
        first: &Path,
        header: Option<Vec<u8>>,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> std::io::Result<Self> {
        for (_, stale) in all_parts(first) {
            match std::fs::remove_file(&stale) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
                _ => {}
            }
        }
        let file = File::create(first)?;
        let mut this = Self::over(first, file, 0, 0, header, policy, retention);
        this.write_header();
        Ok(this)
    }

    /// Writes the header into the new, empty part now (a part is never left without one while
    /// it is known); a write the disk refuses is retried with the next records.
    fn write_header(&mut self) {
        if let (Some(h), Some(file), true) = (&self.header, self.file.as_mut(), self.needs_header) {
            if file.write_all(h).is_ok() {
                self.part_bytes = h.len() as u64;
                self.needs_header = false;
            } else {
                let _ = file.set_len(0);
                use std::io::Seek;
                let _ = file.seek(std::io::SeekFrom::Start(0));
            }
        }
    }

    /// Continues the family at `first` that an earlier writer (a restarted process) left: in
    /// its newest part, cut back to `whole_length` of it (what that writer left whole).
    pub fn append(
        first: &Path,
        header: Option<Vec<u8>>,
        policy: PartPolicy,
        retention: Option<Retention>,
        whole_length: impl FnOnce(&mut File) -> std::io::Result<u64>,
    ) -> std::io::Result<Self> {
        let (index, path) = all_parts(first).pop().unwrap_or((0, first.to_path_buf()));
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)?;
        let whole = whole_length(&mut file)?;
        file.set_len(whole)?;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0))?;
        Ok(Self::over(
            first, file, index, whole, header, policy, retention,
        ))
    }

    fn over(
        first: &Path,
        file: File,
        index: u32,
        part_bytes: u64,
        header: Option<Vec<u8>>,
        policy: PartPolicy,
        retention: Option<Retention>,
    ) -> Self {
        Self {
            first: first.to_path_buf(),
            policy,
            retention,
            header,
            index,
            file: Some(file),
            needs_header: part_bytes == 0,
            part_bytes,
            part_started_s: None,
            pending: Vec::with_capacity(BUFFER_BYTES),
            pending_records: 0,
            pending_span: None,
            retry_at: None,
            loss: WriteLoss::default(),
            deleted: Deleted::default(),
            next_age_check: Instant::now() + AGE_CHECK_EVERY,
        }
    }

    /// Sets the header that starts every part (for writers that learn it with their first
    /// record); the open part gets it if it has nothing yet.
    pub fn set_header(&mut self, header: Vec<u8>) {
        self.header = Some(header);
        self.write_header();
    }

    /// Whether a header is set.
    pub fn has_header(&self) -> bool {
        self.header.is_some()
    }

    /// Appends one record (one or more whole lines) of loop time `at_s`.
    pub fn push(&mut self, record: &[u8], at_s: f64) {
        let bytes = self.part_bytes + self.pending.len() as u64;
        if self.policy.due(bytes, self.part_started_s, at_s) {
            self.flush();
            self.rotate();
        }
        self.part_started_s.get_or_insert(at_s);
        if self.refusing() {
            // The disk refused a moment ago: drop without buffering, retry later.
            self.loss.add(1, record.len() as u64, at_s, at_s);
            return;
        }
        self.pending.extend_from_slice(record);
        self.pending_records += 1;
        self.pending_span = Some(match self.pending_span {
            None => (at_s, at_s),
            Some((a, _)) => (a, at_s),
        });
        if self.pending.len() >= BUFFER_BYTES {
            self.flush();
        }
    }

    fn refusing(&self) -> bool {
        self.retry_at.is_some_and(|t| Instant::now() < t)
    }

    /// Hands the buffered records to the kernel (no fsync): after it a crash of this process
    /// loses nothing pushed before. What the disk refuses is dropped and counted.
    pub fn flush(&mut self) {
        if let (Some(r), true) = (&self.retention, Instant::now() >= self.next_age_check) {
            self.next_age_check = Instant::now() + AGE_CHECK_EVERY;
            let d = r.enforce();
            self.deleted.parts += d.parts;
            self.deleted.bytes += d.bytes;
        }
        if self.pending.is_empty() {
            return;
        }
        if self.refusing() {
            self.drop_pending(None);
            return;
        }
        if let Err(e) = self.write_pending() {
            self.drop_pending(Some(e));
            return;
        }
        self.pending.clear();
        self.pending_records = 0;
        self.pending_span = None;
        self.retry_at = None;
    }

    fn write_pending(&mut self) -> std::io::Result<()> {
        if self.file.is_none() {
            self.file = Some(File::create(part_path(&self.first, self.index))?);
            self.part_bytes = 0;
            self.needs_header = true;
        }
        let file = self.file.as_mut().expect("opened above");
        let header = match (&self.header, self.needs_header) {
            (Some(h), true) => h.as_slice(),
            _ => &[],
        };
        let result = file
            .write_all(header)
            .and_then(|()| file.write_all(&self.pending));
        match result {
            Ok(()) => {
                self.part_bytes += (header.len() + self.pending.len()) as u64;
                self.needs_header = false;
                Ok(())
            }
            Err(e) => {
                // Cut the part back to its last whole record (this frees what was written of
                // the torn one) and write at its end next time. A part that cannot even be cut
                // is left, and the next attempt begins a new one.
                use std::io::Seek;
                let cut = file
                    .set_len(self.part_bytes)
                    .and_then(|()| file.seek(std::io::SeekFrom::Start(self.part_bytes)));
                if cut.is_err() {
                    self.file = None;
                    self.index += 1;
                }
                Err(e)
            }
        }
    }

    fn drop_pending(&mut self, error: Option<std::io::Error>) {
        if self.retry_at.is_none() {
            self.loss.episodes += 1;
        }
        if let Some(e) = error {
            self.loss.last_error = Some(e.to_string());
        }
        if let Some((a, b)) = self.pending_span {
            self.loss
                .add(self.pending_records, self.pending.len() as u64, a, b);
        }
        self.pending.clear();
        self.pending_records = 0;
        self.pending_span = None;
        self.retry_at = Some(Instant::now() + RETRY_EVERY);
    }

    fn rotate(&mut self) {
        self.index += 1;
        self.part_started_s = None;
        self.part_bytes = 0;
        self.needs_header = true;
        // Opened now if the disk lets us, else at the next flush that is allowed to try.
        self.file = File::create(part_path(&self.first, self.index)).ok();
        self.write_header();
        if let Some(r) = &self.retention {
            let d = r.enforce();
            self.deleted.parts += d.parts;
            self.deleted.bytes += d.bytes;
        }
    }

    /// What the disk refused so far.
    pub fn loss(&self) -> &WriteLoss {
        &self.loss
    }

    /// What this writer's retention deleted so far.
    pub fn deleted(&self) -> Deleted {
        self.deleted
    }

    /// The part being written.
    pub fn current_path(&self) -> PathBuf {
        part_path(&self.first, self.index)
    }
}

impl Drop for GrowingFile {
    fn drop(&mut self) {
        self.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> crate::Scratch {
        crate::Scratch::new(&format!("parts-{name}"))
    }

    #[test]
    fn part_names_follow_the_recordings_and_only_they_count_as_parts() {
        let first = Path::new("/x/trajectory.csv");
        assert_eq!(part_path(first, 0), first);
        assert_eq!(part_path(first, 12), Path::new("/x/trajectory-0012.csv"));
        assert_eq!(part_index_of(first, "trajectory-0012.csv"), Some(12));
        assert_eq!(part_index_of(first, "trajectory-12345.csv"), Some(12345));
        assert_eq!(part_index_of(first, "trajectory.csv"), Some(0));
        for not_a_part in [
            "trajectory-12.csv",
            "trajectory-0000.csv",
            "trajectory-00x1.csv",
            "trajectory-0001.csv.tmp",
            "cycles-0001.csv",
            "trajectory-0001.mcap",
        ] {
            assert_eq!(part_index_of(first, not_a_part), None, "{not_a_part}");
        }
    }

    #[test]
    fn parts_rotate_by_size_and_by_loop_time_each_with_its_header() {
        let d = scratch("rotate");
        let first = d.join("t.csv");
        let policy = PartPolicy {
            rotate_bytes: Some(100),
            rotate_secs: None,
        };
        let mut w = GrowingFile::create(&first, Some(b"a,b\n".to_vec()), policy, None).unwrap();
        for i in 0..100 {
            w.push(format!("{i},{}\n", i * 2).as_bytes(), i as f64);
        }
        drop(w);
        let parts = readable_parts(&first);
        assert!(parts.len() > 5, "{parts:?}");
        let mut rows = 0;
        for p in &parts {
            let text = std::fs::read_to_string(p).unwrap();
            assert!(text.starts_with("a,b\n"), "{p:?}: {text}");
            // A part ends at the first record past the limit.
            assert!(text.len() < 100 + 16, "{p:?} is {} bytes", text.len());
            rows += text.lines().count() - 1;
        }
        assert_eq!(rows, 100);

        let by_time = d.join("h.log");
        let policy = PartPolicy {
            rotate_bytes: None,
            rotate_secs: Some(10.0),
        };
        let mut w = GrowingFile::create(&by_time, None, policy, None).unwrap();
        for i in 0..35 {
            w.push(b"x\n", i as f64);
        }
        drop(w);
        let sizes: Vec<usize> = readable_parts(&by_time)
            .iter()
            .map(|p| std::fs::read(p).unwrap().len())
            .collect();
        assert_eq!(sizes, [20, 20, 20, 10]);
    }

    #[test]
    fn retention_keeps_the_families_under_the_budget_deleting_the_oldest_and_never_an_open_part() {
        let d = scratch("keep");
        let a = d.join("a.csv");
        let b = d.join("b.csv");
        let keep = 2_000;
        let policy = PartPolicy {
            rotate_bytes: Some(keep / PARTS_PER_BUDGET),
            rotate_secs: None,
        };
        let retention = Retention::new(
            vec![a.clone(), b.clone()],
            Some(keep),
            None,
            keep / PARTS_PER_BUDGET,
        )
        .unwrap();
        let mut wa =
            GrowingFile::create(&a, Some(b"h\n".to_vec()), policy, Some(retention.clone()))
                .unwrap();
        let mut wb =
            GrowingFile::create(&b, Some(b"h\n".to_vec()), policy, Some(retention.clone()))
                .unwrap();
        let mut most = 0;
        for i in 0..5_000u32 {
            wa.push(format!("{i:08}\n").as_bytes(), f64::from(i));
            wb.push(format!("{i:04}\n").as_bytes(), f64::from(i));
            wa.flush();
            wb.flush();
            most = most.max(retention.bytes_on_disk());
        }
        assert!(most <= keep, "{most} bytes on disk, budget {keep}");
        assert!(
            retention.bytes_on_disk() >= keep / 2 - keep / PARTS_PER_BUDGET,
            "kept too little"
        );
        assert!(wa.deleted().parts + wb.deleted().parts > 50);
        // What is kept is the newest: contiguous, ending in the open part, last rows intact.
        let kept = readable_parts(&a);
        assert_eq!(kept.last().unwrap(), &wa.current_path());
        assert_eq!(kept.len(), all_parts(&a).len());
        drop(wa);
        let last = std::fs::read_to_string(kept.last().unwrap()).unwrap();
        assert!(last.ends_with("00004999\n"), "{last}");
        assert!(first_kept_index(&a).unwrap() > 0);
    }

    #[test]
    fn what_the_disk_refuses_is_dropped_counted_with_its_loop_times_and_never_panics() {
        // /dev/full refuses every write with ENOSPC.
        if !Path::new("/dev/full").exists() {
            return;
        }
        let file = OpenOptions::new().write(true).open("/dev/full").unwrap();
        let mut w = GrowingFile::over(
            Path::new("/dev/full"),
            file,
            0,
            0,
            Some(b"h\n".to_vec()),
            PartPolicy::default(),
            None,
        );
        for i in 0..10 {
            w.push(b"row\n", 1.0 + f64::from(i));
        }
        w.flush();
        for i in 10..20 {
            w.push(b"row\n", 1.0 + f64::from(i));
            w.flush();
        }
        let loss = w.loss().clone();
        assert_eq!(loss.records, 20);
        assert_eq!(loss.bytes, 80);
        assert_eq!((loss.first_s, loss.last_s), (Some(1.0), Some(20.0)));
        assert_eq!(loss.episodes, 1);
        assert!(
            loss.last_error
                .as_deref()
                .unwrap()
                .contains("No space left"),
            "{loss:?}"
        );
        assert_eq!(
            loss.describe("rows"),
            "20 rows (1 KiB) at loop time 1.0 … 20.0 s, 1 span: No space left on device (os error 28)"
        );
    }
}
