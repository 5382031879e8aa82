//! Variant swaps at a cycle boundary: the new law starts from the old θ̂ (bumpless), optionally
//! blends its output in over N cycles, and every swap records its latency and its bump.
//!
//! `Swapper::step` is on the hard path: a swap moves laws by value (they hold no heap memory),
//! so it allocates, locks and frees nothing.

use crate::rig::{AnyLaw, JointValues, Joints, Rig, JOINTS};
use crate::{ControlStep, ControllerCore, SetupError};
use torqueloop_board::Measurement;
use torqueloop_config::{limits, Config};

/// The law type the controller runs.
pub type ArmLaw = AnyLaw;

/// A law built and checked off the hard path, waiting for its cycle.
#[derive(Debug, Clone, Copy)]
pub struct PendingSwap {
    /// Who asked (a schedule index or a request number), echoed in the event.
    pub id: u64,
    /// The new law.
    pub law: ArmLaw,
    /// Take effect at this seq (or the first one after it); `None`: the next cycle.
    pub at_seq: Option<u64>,
    /// Cycles of linear blending from the old law's u to the new law's.
    pub blend_cycles: u32,
    /// The seq the swap counts as requested at (a request: the first cycle after it reached
    /// the controller); `None`: `at_seq`, or the cycle the loop first sees it.
    pub requested_seq: Option<u64>,
}

/// What one swap did. Serialised with `"kind": "swap"`, beside the plant's handovers. One
/// definition for the loop (`S` = `&'static str`, `Copy`, no allocation) and for the file
/// that lists it (`S` = `String`, controller.json's `swaps`, [`SwapEvent::to_row`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename = "swap")]
pub struct SwapEvent<S = &'static str> {
    /// The requester's id.
    pub id: u64,
    /// The new law.
    pub variant: S,
    /// The law it replaced.
    pub from: S,
    /// The seq the swap was asked for (`at_seq`, or the cycle the request reached the loop).
    pub requested_seq: u64,
    /// The first seq computed by the new law.
    pub effective_seq: u64,
    /// effective − requested.
    pub latency_cycles: u64,
    /// |u_new − u_old| per joint on the switching cycle (both computed on the same sample);
    /// NaN until measured.
    pub bump: JointValues,
    /// max_j |θ̂_new,j − θ̂_old,j| right after the transfer (non-zero only where the old
    /// estimate lay outside the new law's bounds).
    pub estimate_jump: f64,
    /// Blend length.
    pub blend_cycles: u32,
    /// Why the swap was refused (`None`: carried out). Scheduled swaps are checked at start-up,
    /// so a refused one never gets here; requests answer with their refusal instead.
    pub refused: Option<S>,
}

impl SwapEvent {
    /// The event as a file lists it: its texts owned.
    pub fn to_row(&self) -> SwapEvent<String> {
        SwapEvent {
            id: self.id,
            variant: self.variant.to_owned(),
            from: self.from.to_owned(),
            requested_seq: self.requested_seq,
            effective_seq: self.effective_seq,
            latency_cycles: self.latency_cycles,
            bump: self.bump,
            estimate_jump: self.estimate_jump,
            blend_cycles: self.blend_cycles,
            refused: self.refused.map(str::to_owned),
        }
    }
}

struct Blend {
    old: ArmLaw,
    k: u32,
    n: u32,
}

/// A swap waiting for its cycle.
struct Pending {
    swap: PendingSwap,
    /// The seq it counts as requested at, once the loop has seen it.
    seen: Option<u64>,
    /// Set by [`Swapper::prepare`]: the new law already holds the old θ̂ after the last step
    /// (the estimate jump, max_j |Δθ̂_j|).
    adopted: Option<f64>,
}

/// A swap carried out whose bump is still to be measured: the old law, as it was before the
/// swap cycle, steps on the same sample once the new law's command is out.
struct Unfinished {
    old: ArmLaw,
    seq: u64,
    m: Measurement<JOINTS>,
    new_u: Joints,
    event: SwapEvent,
}

/// Holds at most one pending swap and one blend in progress.
#[derive(Default)]
pub struct Swapper {
    pending: Option<Pending>,
    blend: Option<Blend>,
    unfinished: Option<Unfinished>,
}

impl Swapper {
    /// Queues `swap`; `false` (nothing queued) while another swap is pending or blending.
    pub fn offer(&mut self, swap: PendingSwap) -> bool {
        if self.busy() {
            return false;
        }
        self.pending = Some(Pending {
            swap,
            seen: None,
            adopted: None,
        });
        true
    }

    /// Off the critical path (after the command is sent): if the pending swap is due at
    /// `next_seq`, moves the old law's θ̂ into the new law now, so the swap cycle only steps
    /// both laws. θ̂ does not change between steps, so this is exactly what the swap cycle would
    /// compute; touching the new law here also brings it into this core's cache.
    pub fn prepare(&mut self, core: &ControllerCore, next_seq: u64) {
        if let Some(p) = &mut self.pending {
            if p.swap.at_seq.is_none_or(|at| next_seq >= at) {
                let theta_old = core.law().estimate();
                p.swap.law.adopt_estimate(&theta_old);
                p.adopted = Some(p.swap.law.estimate_jump(&theta_old));
            }
        }
    }

    /// Whether a swap is pending, blending or not yet finished.
    pub fn busy(&self) -> bool {
        self.pending.is_some() || self.blend.is_some() || self.unfinished.is_some()
    }

    /// Completes the swap of the last [`Swapper::step`], if it made one: steps the old law on
    /// the same sample for the bump and returns the swap's record. The loop calls it after the
    /// command is sent, so the swap cycle's critical path computes one law, not two.
    pub fn finish(&mut self, core: &ControllerCore) -> Option<SwapEvent> {
        let Unfinished {
            mut old,
            seq,
            m,
            new_u,
            mut event,
        } = self.unfinished.take()?;
        let old_step = core.step_law(&mut old, seq, &m);
        event.bump = JointValues::of(&(new_u - old_step.u).abs(), core.dof());
        Some(event)
    }

    /// Computes cycle `seq`, carrying out a due swap at this boundary. A swap without blending
    /// returns its record from [`Swapper::finish`], which must be called before the next step.
    #[inline]
    pub fn step(
        &mut self,
        core: &mut ControllerCore,
        seq: u64,
        m: &Measurement<JOINTS>,
    ) -> (ControlStep, Option<SwapEvent>) {
        let due = match &mut self.pending {
            Some(p) => {
                p.seen
                    .get_or_insert(p.swap.requested_seq.or(p.swap.at_seq).unwrap_or(seq));
                p.swap.at_seq.is_none_or(|at| seq >= at)
            }
            None => false,
        };
        if due {
            if let Some(Pending {
                mut swap,
                seen: Some(requested),
                adopted,
            }) = self.pending.take()
            {
                let from = core.law().variant();
                let estimate_jump = adopted.unwrap_or_else(|| {
                    let theta_old = core.law().estimate();
                    swap.law.adopt_estimate(&theta_old);
                    swap.law.estimate_jump(&theta_old)
                });
                let variant = swap.law.variant();
                // `old` is the replaced law as it was before this cycle.
                let mut old = core.replace_law(swap.law);
                let new_step = core.step(seq, m);
                let event = SwapEvent {
                    id: swap.id,
                    variant: variant.id(),
                    from: from.id(),
                    requested_seq: requested,
                    effective_seq: seq,
                    latency_cycles: seq.saturating_sub(requested),
                    bump: JointValues::new(&[f64::NAN; JOINTS][..core.dof()]),
                    estimate_jump,
                    blend_cycles: swap.blend_cycles,
                    refused: None,
                };
                if swap.blend_cycles > 0 {
                    // Blending starts from the old law's output: both are needed now.
                    let old_step = core.step_law(&mut old, seq, m);
                    self.blend = Some(Blend {
                        old,
                        k: 0,
                        n: swap.blend_cycles,
                    });
                    let event = SwapEvent {
                        bump: JointValues::of(&(new_step.u - old_step.u).abs(), core.dof()),
                        ..event
                    };
                    return (old_step, Some(event));
                }
                self.unfinished = Some(Unfinished {
                    old,
                    seq,
                    m: *m,
                    new_u: new_step.u,
                    event,
                });
                return (new_step, None);
            }
        }
        if let Some(blend) = &mut self.blend {
            let old_step = core.step_law(&mut blend.old, seq, m);
            let mut step = core.step(seq, m);
            blend.k += 1;
            let alpha = f64::from(blend.k) / f64::from(blend.n);
            step.u = old_step.u * (1.0 - alpha) + step.u * alpha;
            if blend.k >= blend.n {
                self.blend = None;
            }
            return (step, None);
        }
        (core.step(seq, m), None)
    }
}

/// A `[[swap]]` that cannot be carried out.
#[derive(Debug, thiserror::Error)]
#[error("swap[{index}] (at {at_s} s to {variant}): {reason}")]
pub struct ScheduleError {
    /// Its index in the file.
    pub index: usize,
    /// Its time.
    pub at_s: f64,
    /// Its variant.
    pub variant: &'static str,
    /// Why (a config error or the failed inequalities).
    pub reason: String,
}

/// The `[[swap]]` schedule of `cfg`, each law built and checked against the paper's conditions
/// now, so that the loop only moves ready laws. In time order.
pub fn scheduled_swaps(cfg: &Config, rig: &Rig) -> Result<Vec<PendingSwap>, ScheduleError> {
    let mut order: Vec<usize> = (0..cfg.swap.len()).collect();
    order.sort_by(|&a, &b| cfg.swap[a].at_s.total_cmp(&cfg.swap[b].at_s));
    let mut out = Vec::with_capacity(order.len());
    for index in order {
        let s = &cfg.swap[index];
        let fail = |reason: String| ScheduleError {
            index,
            at_s: s.at_s,
            variant: s.variant.id(),
            reason,
        };
        // `Config` validation refuses these too; a configuration built in code is checked here.
        let at_seq = limits::cycles_in(s.at_s, cfg.r#loop.period_s);
        if !(s.at_s.is_finite() && s.at_s >= 0.0) || at_seq > cfg.max_schedule_ahead_cycles() {
            return Err(fail(format!(
                "at_s must be at most {} s (one hour) after the start",
                limits::MAX_SCHEDULE_AHEAD_S
            )));
        }
        if s.blend_cycles > limits::MAX_BLEND_CYCLES {
            return Err(fail(format!(
                "blend_cycles {} is more than the limit of {}",
                s.blend_cycles,
                limits::MAX_BLEND_CYCLES
            )));
        }
        let swap_cfg = cfg
            .for_swap(s.variant, &s.set)
            .map_err(|e| fail(e.to_string()))?;
        let core =
            ControllerCore::new(&swap_cfg, rig).map_err(|e: SetupError| fail(e.to_string()))?;
        out.push(PendingSwap {
            id: index as u64,
            law: *core.law(),
            at_seq: Some(at_seq),
            blend_cycles: s.blend_cycles,
            requested_seq: None,
        });
    }
    Ok(out)
}

/// A swap as a recording tells it, to be carried out again at the same seq: the law, its
/// overrides and blend, and the first seq it computed.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedSwap {
    /// The first seq under the new law.
    pub effective_seq: u64,
    /// The new law.
    pub variant: torqueloop_config::VariantId,
    /// Its `controller.*` overrides of the Table I preset.
    pub set: Vec<String>,
    /// Its blend length.
    pub blend_cycles: u32,
}

/// The schedule that swaps as `swaps` did (in seq order), each law built and checked as the
/// controller built it. A swap prepared for its seq transfers θ̂ exactly as one requested for
/// the next cycle, so replaying a run's requests and its `[[swap]]` entries alike this way
/// computes the same commands.
pub fn recorded_swaps(
    cfg: &Config,
    rig: &Rig,
    swaps: &[RecordedSwap],
) -> Result<Vec<PendingSwap>, ScheduleError> {
    let mut order: Vec<&RecordedSwap> = swaps.iter().collect();
    order.sort_by_key(|s| s.effective_seq);
    order
        .into_iter()
        .enumerate()
        .map(|(index, s)| {
            let fail = |reason: String| ScheduleError {
                index,
                at_s: s.effective_seq as f64 * cfg.r#loop.period_s,
                variant: s.variant.id(),
                reason,
            };
            let swap_cfg = cfg
                .for_swap(s.variant, &s.set)
                .map_err(|e| fail(e.to_string()))?;
            let core =
                ControllerCore::new(&swap_cfg, rig).map_err(|e: SetupError| fail(e.to_string()))?;
            Ok(PendingSwap {
                id: index as u64,
                law: *core.law(),
                at_seq: Some(s.effective_seq),
                blend_cycles: s.blend_cycles,
                requested_seq: None,
            })
        })
        .collect()
}

/// Offers the next scheduled swap when none is in progress (`schedule` is in time order).
#[inline]
pub fn feed(swapper: &mut Swapper, schedule: &[PendingSwap], next: &mut usize) {
    if !swapper.busy() {
        if let Some(s) = schedule.get(*next) {
            if swapper.offer(*s) {
                *next += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schedule_built_in_code_gets_the_configs_bounds() {
        let mut cfg = Config::default();
        cfg.swap.push(torqueloop_config::SwapSection {
            at_s: 1e12,
            variant: torqueloop_config::VariantId::Spdhc,
            set: Vec::new(),
            blend_cycles: 0,
        });
        let rig = Rig::of(&cfg).unwrap();
        let e = scheduled_swaps(&cfg, &rig).unwrap_err().to_string();
        assert!(e.contains("at most 3600 s"), "{e}");
        cfg.swap[0].at_s = 3.0;
        cfg.swap[0].blend_cycles = u32::MAX;
        let e = scheduled_swaps(&cfg, &rig).unwrap_err().to_string();
        assert!(e.contains("limit of 100000"), "{e}");
        cfg.swap[0].blend_cycles = 10;
        assert_eq!(scheduled_swaps(&cfg, &rig).unwrap()[0].at_seq, Some(1200));
    }
}
