//! Step-by-step clock runs at one and two threads: CUBA-like recurrent
//! LIF networks (80 % excitatory, 80 synapses per neuron, delay 1 step) of
//! several sizes, the thread team's split of each step against one
//! thread. A benchmark, not a test: it prints a table (microseconds per
//! step, fastest of `ROUNDS` runs, the two thread counts alternating) and
//! checks that both give the same spikes and states.
//!
//!     cargo run --release --example snn_threads
//!
//! `parallel_min_neurons` is the engine's default (below it a population
//! is updated on one thread) except in the rows marked "forced", which
//! split every population to show what the split costs there.

use spikemap::rng::Rng;
use spikemap::snn::{
    Connectivity, CubaLif, Delays, LifParams, Network, NetworkBuilder, PopId, Weights,
    DEFAULT_PARALLEL_MIN_NEURONS,
};

const ROUNDS: usize = 5;
const FAN_OUT: usize = 80;

/// A fixed fan-out random graph from `first..last` onto `0..n`, one
/// seeded stream per source (the same graph at every thread count): every
/// neuron has exactly 80 targets, so the sizes compare at a fixed load per
/// neuron (`Connectivity::bernoulli` draws a binomial out-degree).
fn fan_out(first: u32, last: u32, n: u32, seed: u64) -> Connectivity {
    let (mut pre, mut post) = (Vec::new(), Vec::new());
    for i in first..last {
        let mut rng = Rng::stream(seed, i as u64);
        for _ in 0..FAN_OUT {
            pre.push(i);
            post.push(rng.below(n as u64) as u32);
        }
    }
    Connectivity::Pairs { pre, post }
}

fn network(n: usize, threads: usize, parallel_min: usize) -> Network {
    let mut b = NetworkBuilder::new(0.1).expect("dt");
    b.seed(1)
        .threads(threads)
        .expect("threads")
        .parallel_min_neurons(parallel_min);
    let lif = b
        .add_population("lif", n, CubaLif::new(LifParams::cuba()))
        .expect("population");
    let (m, exc) = (n as u32, (n * 4 / 5) as u32);
    b.connect(
        lif,
        lif,
        "exc",
        fan_out(0, exc, m, 3),
        Weights::Uniform(1.62),
        Delays::Uniform(1),
    )
    .expect("exc");
    b.connect(
        lif,
        lif,
        "inh",
        fan_out(exc, m, m, 4),
        Weights::Uniform(-9.0),
        Delays::Uniform(1),
    )
    .expect("inh");
    let v: Vec<f64> = (0..n)
        .map(|i| -60.0 + 10.0 * ((i * 7919 % n) as f64 / n as f64))
        .collect();
    b.set_state(lif, "v", &v).expect("v");
    b.build().expect("build")
}

/// Microseconds per step of one run, its spike count and a digest of the
/// final state.
fn time(n: usize, threads: usize, parallel_min: usize, steps: u64) -> (f64, u64, u64) {
    let mut net = network(n, threads, parallel_min);
    let start = std::time::Instant::now();
    net.run(steps).unwrap();
    let us = start.elapsed().as_secs_f64() / steps as f64 * 1e6;
    let digest = ["v", "i_e", "i_i"]
        .iter()
        .flat_map(|var| net.state(PopId(0), var).expect("state"))
        .fold(0u64, |h, x| h.rotate_left(7) ^ x.to_bits());
    (us, net.stats().spikes(), digest)
}

fn main() {
    println!("| neurons | split | 1 thread (us/step) | 2 threads (us/step) | 1 / 2 | spikes | same bits |");
    println!("|---|---|---|---|---|---|---|");
    let rows = [
        (4_000, DEFAULT_PARALLEL_MIN_NEURONS, "default"),
        (4_000, 1, "forced"),
        (8_000, DEFAULT_PARALLEL_MIN_NEURONS, "default"),
        (16_000, DEFAULT_PARALLEL_MIN_NEURONS, "default"),
        (64_000, DEFAULT_PARALLEL_MIN_NEURONS, "default"),
    ];
    for (n, parallel_min, label) in rows {
        let steps = (40_000_000 / n as u64).clamp(500, 10_000);
        let (mut t1, mut t2) = (f64::MAX, f64::MAX);
        let mut same = true;
        let mut spikes = 0;
        for _ in 0..ROUNDS {
            let a = time(n, 1, parallel_min, steps);
            let b = time(n, 2, parallel_min, steps);
            t1 = t1.min(a.0);
            t2 = t2.min(b.0);
            same &= a.1 == b.1 && a.2 == b.2;
            spikes = a.1;
        }
        println!(
            "| {n} | {label} | {t1:.2} | {t2:.2} | {:.2}x | {spikes} | {} |",
            t1 / t2,
            if same { "yes" } else { "NO" }
        );
    }
}
