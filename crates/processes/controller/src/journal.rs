//! `controller.json` kept current while the controller runs, off the hard thread: the swap
//! worker records every swap carried out and every request refused as it learns of them and
//! rewrites the file (atomically: write, then rename) when something changed and at least once a
//! second, with `complete: false`. The controller's last write at a clean stop says
//! `complete: true`. So a SIGKILL loses at most the last second, and the lists are bounded.

use crate::switch::RefusedSwap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use torqueloop_cycle::swap::SwapEvent;
use torqueloop_report::artifacts::{write_json_atomic, ControllerFile, CONTROLLER_JSON};

/// Swaps and refusals listed one by one; more are carried out (or refused) but not listed.
pub const MAX_LISTED: usize = 1024;

/// The file and what it says so far.
pub struct Journal {
    path: PathBuf,
    file: ControllerFile,
    dirty: bool,
    written: Option<Instant>,
}

impl Journal {
    /// For a controller of `source_id` starting with `variant`, writing into `dir`.
    pub fn new(dir: &Path, source_id: u32, variant: &str, standby: bool) -> Self {
        Self {
            path: dir.join(CONTROLLER_JSON),
            file: ControllerFile {
                complete: false,
                source_id,
                variant: variant.into(),
                cycles: 0,
                standby,
                estimate_syncs: 0,
                swaps: Vec::new(),
                refused_swaps: Vec::new(),
                publish_failures: 0,
                loop_allocations: Default::default(),
                heap_live_bytes: 0,
            },
            dirty: true,
            written: None,
        }
    }

    /// A swap carried out (scheduled or requested).
    pub fn swap(&mut self, e: &SwapEvent) {
        if self.file.swaps.len() < MAX_LISTED {
            self.file.swaps.push(SwapEvent::to_row(e));
            self.dirty = true;
        }
    }

    /// A request refused.
    pub fn refused(&mut self, r: &RefusedSwap) {
        if self.file.refused_swaps.len() < MAX_LISTED {
            self.file.refused_swaps.push(r.clone());
            self.dirty = true;
        }
    }

    /// Rewrites the file if something changed, or a second passed; `cycles` is the commands
    /// sent so far.
    pub fn tick(&mut self, cycles: u64) {
        let due = self
            .written
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(1));
        if !(self.dirty || due && cycles != self.file.cycles) {
            return;
        }
        self.file.cycles = cycles;
        self.file.heap_live_bytes = torqueloop_rt::live_heap_bytes();
        match write_json_atomic(&self.path, &self.file) {
            Ok(()) => {
                self.dirty = false;
                self.written = Some(Instant::now());
            }
            Err(e) => {
                // Said once per failure streak: the loop goes on without its journal.
                if self.written.is_some() || self.dirty {
                    torqueloop_rt::say!("controller: {e}; controller.json is not kept current");
                }
                self.written = Some(Instant::now());
                self.dirty = false;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_follows_the_swaps_and_refusals_as_they_happen() {
        let dir = std::env::temp_dir().join(format!("torqueloop-journal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut j = Journal::new(&dir, 1, "spd", false);
        j.tick(0);
        let read = || -> ControllerFile {
            torqueloop_report::artifacts::read_json(&dir.join(CONTROLLER_JSON)).unwrap()
        };
        assert!(!read().complete && read().swaps.is_empty());
        j.refused(&RefusedSwap {
            variant: "spdhc".into(),
            requested_seq: 7,
            refused: "(25) fails".into(),
        });
        j.tick(8);
        let f = read();
        assert_eq!((f.cycles, f.refused_swaps.len()), (8, 1));
        assert_eq!(f.refused_swaps[0].refused, "(25) fails");
        for _ in 0..MAX_LISTED + 5 {
            j.refused(&RefusedSwap {
                variant: "x".into(),
                requested_seq: 0,
                refused: "no".into(),
            });
        }
        j.tick(9);
        assert_eq!(read().refused_swaps.len(), MAX_LISTED, "bounded");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
