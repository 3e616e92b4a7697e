//! What a running step may touch: the lake, its run and shard, its seed, the interrupt flag and progress bars.

use indicatif::MultiProgress;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use wriggler_lake::Lake;

/// A flag raised by Ctrl-C (or a test); long work polls it and stops cleanly, recording partial data as
/// `interrupted`.
#[derive(Clone, Debug, Default)]
pub struct Interrupt(Arc<AtomicBool>);

impl Interrupt {
    /// A new, lowered flag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Raises the flag.
    pub fn raise(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether the flag is raised.
    pub fn is_raised(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Which part of the independent work units this process runs (`--shard i/n`); each shard writes its own
/// lake partition (`shard=i`), and readers see all partitions as one table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard's index, `0 <= index < count`.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Default for Shard {
    fn default() -> Self {
        Self { index: 0, count: 1 }
    }
}

impl Shard {
    /// Parses `i/n`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("shard `{text}`: expected INDEX/COUNT, e.g. 0/4"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("shard `{text}`: index `{i}` is not a number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("shard `{text}`: count `{n}` is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard `{text}`: need 0 <= index < count"));
        }
        Ok(Self { index, count })
    }

    /// Whether this shard runs work unit `unit` (units are dealt round-robin).
    pub fn owns(&self, unit: usize) -> bool {
        unit % self.count as usize == self.index as usize
    }
}

/// Everything a step may use while it runs.
pub struct StepContext<'a> {
    /// The lake the run writes to.
    pub lake: &'a Lake,
    /// The run's id (its lake partition).
    pub run_id: &'a str,
    /// The step's id in the pipeline.
    pub step_id: &'a str,
    /// Which shard of the work this process runs: its lake partition.
    pub shard: Shard,
    /// In a shard run, at the step whose units the shards deal among themselves ([`crate::Plugin::SHARDS_UNITS`]):
    /// which of them this process runs. The step runs those, records them, and returns without assembling its
    /// outputs (the runner stops the shard run there); `None` everywhere else.
    pub unit_shard: Option<Shard>,
    /// The step's seed (derived from the pipeline seed and the step id unless the step sets one).
    pub seed: u64,
    /// Recompute instead of reusing cached rollouts.
    pub force: bool,
    /// Raised when the user interrupts.
    pub interrupt: &'a Interrupt,
    /// Where steps add progress bars (hidden when stderr is not a terminal).
    pub progress: &'a MultiProgress,
    /// For each connected input slot (`slot` or `slot[i]`), the step that produced it and the run whose
    /// lake rows hold that step's records: another run when the step was served from that run's cache.
    pub input_sources: &'a BTreeMap<String, InputSource>,
}

impl StepContext<'_> {
    /// The units of `total` this process runs: all of them, or its shard's ([`StepContext::unit_shard`]).
    pub fn owned_units(&self, total: usize) -> Vec<usize> {
        (0..total)
            .filter(|unit| self.unit_shard.is_none_or(|shard| shard.owns(*unit)))
            .collect()
    }
}

/// Where an input came from: the producing step, and the run that computed it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputSource {
    /// The producing step's id.
    pub step: String,
    /// The run that computed the step's outputs (and wrote its table rows).
    pub run: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_deal_units_round_robin() {
        let s = Shard::parse("1/3").unwrap();
        let owned: Vec<usize> = (0..7).filter(|u| s.owns(*u)).collect();
        assert_eq!(owned, vec![1, 4]);
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("x").is_err());
    }
}
