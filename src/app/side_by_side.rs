//! `granpile bench --grains A,B,… --threads S,T,…`: the benchmark heap at several sizes and thread counts,
//! timed side by side in one run.
//!
//! On a shared machine the same binary moves by more than the differences a scaling table or a thread
//! speed-up has to show (1.6× between two runs of the 10³ heap, docs/SPEED.md, "Session 12"), so separate
//! runs cannot measure them. Here every configuration (size × thread count) gets its own engine, settled as
//! in a plain `bench`, and the timed blocks then go round by round: each round times one block of every
//! configuration, one after the other, so a burst of load falls on the blocks of one round together. Each
//! ratio is the median over rounds of the ratio of two blocks of the same round. Blocks are sized to the
//! same free-grain steps (`--steps` steps of the largest heap; the fixed grains are 23–28 % of the slots
//! at 10³–10⁵), so that they take about the same time.
//!
//! The engines of one size step the same steps, so they must end in the same state whatever their thread
//! counts: the state hashes are compared, the determinism check of the parallel force loop.

use std::fmt;

use serde::Serialize;

use crate::app::bench::{bench_scenario, check_blocks, median, settled_heap, time_block, HeapEnd};
use crate::app::memory;
use crate::engine::{self, Engine, EngineKind, Precision};
use crate::error::{Error, Result};
use crate::protocol::driver::Guard;

/// What to time side by side.
#[derive(Clone, Debug, PartialEq)]
pub struct SideBySideOptions {
    /// The engine.
    pub engine: EngineKind,
    /// Approximate free grains of each heap, ascending after deduplication.
    pub sizes: Vec<usize>,
    /// Force-loop threads of each configuration (0: all cores).
    pub threads: Vec<usize>,
    /// Timed steps of a block of the largest heap; smaller heaps step more, to the same free-grain steps asked for.
    pub steps: u64,
    /// Rounds.
    pub rounds: usize,
    /// Untimed steps before the first round, for every engine.
    pub warmup: u64,
}

/// One configuration's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Configuration {
    /// Free grains asked for (`--grains`).
    pub grains_asked: usize,
    /// Force-loop threads.
    pub threads: usize,
    /// The heap at the end: grains, contacts, memory (grown while this configuration's engine was built and
    /// warmed up, the earlier ones alive), state hash.
    #[serde(flatten)]
    pub heap: HeapEnd,
    /// Steps of each block.
    pub steps_per_block: u64,
    /// Rate of each round's block, particle-steps per second.
    pub samples: Vec<f64>,
    /// Median of `samples`.
    pub particle_steps_per_s: f64,
    /// Median over rounds of this block's rate over the smallest heap's with the same threads (the
    /// scaling); 1 for the smallest heap.
    pub vs_smallest: f64,
    /// Median over rounds of this block's rate over the same heap's with the first thread count (the
    /// speed-up); 1 for the first thread count.
    pub vs_first_threads: f64,
}

/// `bench --grains … --threads …` output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SideBySideReport {
    /// The engine.
    pub engine: EngineKind,
    /// Untimed warm-up steps of every engine.
    pub warmup_steps: u64,
    /// Rounds timed.
    pub rounds: usize,
    /// Every configuration, by size, then thread count as given.
    pub configurations: Vec<Configuration>,
    /// Whether the engines of every size ended in one state whatever their thread counts.
    pub deterministic: bool,
}

/// A configuration's engine while it runs.
struct Running {
    engine: Box<dyn Engine>,
    guard: Option<Guard>,
    size: usize,
    threads: usize,
    steps: u64,
    samples: Vec<f64>,
    memory_bytes: Option<u64>,
}

/// Times the configurations of `opts` round by round (module docs).
pub fn side_by_side(opts: &SideBySideOptions) -> Result<SideBySideReport> {
    check_blocks(opts.steps, opts.rounds)?;
    let mut sizes = opts.sizes.clone();
    sizes.sort_unstable();
    sizes.dedup();
    let mut threads: Vec<usize> = Vec::new();
    for t in opts.threads.iter().map(|&t| engine::resolve_threads(t)) {
        if !threads.contains(&t) {
            threads.push(t);
        }
    }
    let Some(&largest) = sizes.last() else {
        return Err(Error::input("--grains", "give at least one size"));
    };
    if threads.is_empty() {
        return Err(Error::input("--threads", "give at least one thread count"));
    }
    let mut running = Vec::new();
    for &size in &sizes {
        let scenario = bench_scenario(size)?;
        for &t in &threads {
            let ((engine, guard), memory_bytes) = memory::grown_by(|| {
                settled_heap(&scenario, opts.engine, Precision::F64, opts.warmup, Some(t))
            })?;
            let steps = (opts.steps as f64 * largest as f64 / size as f64).ceil() as u64;
            running.push(Running {
                engine,
                guard,
                size,
                threads: t,
                steps: steps.max(1),
                samples: Vec::with_capacity(opts.rounds),
                memory_bytes,
            });
        }
    }
    for _ in 0..opts.rounds {
        for r in &mut running {
            let (rate, _) = time_block(r.engine.as_mut(), &r.guard, r.steps)?;
            r.samples.push(rate);
        }
    }
    let of = |size: usize, t: usize| {
        running
            .iter()
            .find(|r| r.size == size && r.threads == t)
            .expect("every size has every thread count")
    };
    let paired = |a: &Running, b: &Running| {
        let ratios: Vec<f64> = a
            .samples
            .iter()
            .zip(&b.samples)
            .map(|(x, y)| x / y)
            .collect();
        median(&ratios)
    };
    let configurations: Vec<Configuration> = running
        .iter()
        .map(|r| Configuration {
            grains_asked: r.size,
            threads: r.threads,
            heap: HeapEnd::of(r.engine.as_ref(), r.memory_bytes),
            steps_per_block: r.steps,
            samples: r.samples.clone(),
            particle_steps_per_s: median(&r.samples),
            vs_smallest: paired(r, of(sizes[0], r.threads)),
            vs_first_threads: paired(r, of(r.size, threads[0])),
        })
        .collect();
    let deterministic = differing_sizes(&configurations).is_empty();
    Ok(SideBySideReport {
        engine: opts.engine,
        warmup_steps: opts.warmup,
        rounds: opts.rounds,
        configurations,
        deterministic,
    })
}

impl SideBySideReport {
    /// The state hashes of every size whose thread counts ended in different states, e.g. `10000 grains: 1
    /// thread 3f…, 2 threads 9a…` (empty when [`Self::deterministic`]).
    pub fn differing_hashes(&self) -> String {
        differing_sizes(&self.configurations)
            .into_iter()
            .map(|n| {
                let each: Vec<String> = of_size(&self.configurations, n)
                    .map(|c| {
                        let plural = if c.threads == 1 { "" } else { "s" };
                        format!("{} thread{plural} {}", c.threads, c.heap.state_hash)
                    })
                    .collect();
                format!("{n} grains: {}", each.join(", "))
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// The configurations of the size asked `n`.
fn of_size(all: &[Configuration], n: usize) -> impl Iterator<Item = &Configuration> + Clone {
    all.iter().filter(move |c| c.grains_asked == n)
}

/// The sizes asked whose configurations do not all share one state hash, in order.
fn differing_sizes(all: &[Configuration]) -> Vec<usize> {
    let mut sizes: Vec<usize> = all.iter().map(|c| c.grains_asked).collect();
    sizes.dedup();
    sizes.retain(|&n| {
        let mut hashes = of_size(all, n).map(|c| &c.heap.state_hash);
        let first = hashes.next();
        hashes.any(|h| Some(h) != first)
    });
    sizes
}

impl fmt::Display for SideBySideReport {
    /// A table: one line per configuration with its median rate and the paired ratios.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} engine, {} warm-up steps, {} rounds (each ratio: median over rounds of two blocks of one round)",
            self.engine, self.warmup_steps, self.rounds
        )?;
        writeln!(
            f,
            "{:>8} {:>7} {:>8} {:>7} {:>9} {:>6} {:>18} {:>12} {:>14} {:>8}",
            "grains",
            "free",
            "contacts",
            "sliding",
            "steps",
            "thr",
            "particle-steps/s",
            "/ smallest",
            "/ first thr",
            "B/grain"
        )?;
        for c in &self.configurations {
            writeln!(
                f,
                "{:>8} {:>7} {:>8} {:>7} {:>9} {:>6} {:>18.4e} {:>12.3} {:>14.3} {:>8}",
                c.heap.grains,
                c.heap.free_grains,
                c.heap.contacts,
                c.heap.sliding,
                c.steps_per_block,
                c.threads,
                c.particle_steps_per_s,
                c.vs_smallest,
                c.vs_first_threads,
                memory::table_cell(c.heap.bytes_per_grain)
            )?;
        }
        let verdict = if self.deterministic {
            "the same state hash for every thread count of each size"
        } else {
            "STATE HASHES DIFFER between thread counts of one size: the parallel force loop is not deterministic"
        };
        write!(f, "determinism: {verdict}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(sizes: &[usize], threads: &[usize]) -> SideBySideOptions {
        SideBySideOptions {
            engine: EngineKind::Native,
            sizes: sizes.to_vec(),
            threads: threads.to_vec(),
            steps: 5,
            rounds: 2,
            warmup: 10,
        }
    }

    #[test]
    fn repeated_sizes_and_thread_counts_are_one_configuration() {
        let r = side_by_side(&opts(&[60, 30, 60], &[1, 1])).unwrap();
        let keys: Vec<_> = r
            .configurations
            .iter()
            .map(|c| (c.grains_asked, c.threads))
            .collect();
        assert_eq!(keys, [(30, 1), (60, 1)]);
        // 5 steps of the 60-grain heap, 10 of the 30-grain one: the same free-grain steps asked for.
        assert_eq!(r.configurations[0].steps_per_block, 10);
        assert_eq!(r.configurations[1].steps_per_block, 5);
        assert!(r.deterministic);
        assert_eq!(r.configurations[0].vs_smallest, 1.0);
        assert_eq!(r.configurations[1].vs_first_threads, 1.0);
    }

    /// The determinism check compares hashes within a size only, and names each differing size with its
    /// thread counts' hashes: the report a failing `bench` prints before it exits with code 1.
    #[test]
    fn differing_hashes_within_a_size_are_named() {
        let config = |grains_asked, threads, hash: &str| Configuration {
            grains_asked,
            threads,
            heap: HeapEnd {
                grains: grains_asked,
                free_grains: grains_asked,
                contacts: 0,
                sliding: 0,
                rolling_at_cap: 0,
                memory_bytes: None,
                bytes_per_grain: None,
                state_hash: hash.into(),
            },
            steps_per_block: 1,
            samples: vec![1.0],
            particle_steps_per_s: 1.0,
            vs_smallest: 1.0,
            vs_first_threads: 1.0,
        };
        let all = vec![
            config(30, 1, "aa"),
            config(30, 2, "aa"),
            config(60, 1, "bb"),
            config(60, 2, "cc"),
            config(90, 1, "dd"),
        ];
        // Sizes differ from each other (30: aa, 90: dd); only 60 differs within itself.
        assert_eq!(differing_sizes(&all), [60]);
        assert!(differing_sizes(&all[..2]).is_empty());
        let report = SideBySideReport {
            engine: EngineKind::Native,
            warmup_steps: 0,
            rounds: 1,
            configurations: all,
            deterministic: false,
        };
        assert_eq!(
            report.differing_hashes(),
            "60 grains: 1 thread bb, 2 threads cc"
        );
    }

    #[test]
    fn empty_or_zero_requests_name_the_flag() {
        let field = |o: &SideBySideOptions| match side_by_side(o) {
            Err(Error::Input { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(&opts(&[], &[1])), "--grains");
        assert_eq!(field(&opts(&[30], &[])), "--threads");
        assert_eq!(
            field(&SideBySideOptions {
                steps: 0,
                ..opts(&[30], &[1])
            }),
            "--steps"
        );
        assert_eq!(
            field(&SideBySideOptions {
                rounds: 0,
                ..opts(&[30], &[1])
            }),
            "--repeats"
        );
    }
}
