//! What this CPU can do for the simulator's two inner loops, measured, to
//! set the engine's figures against (BENCHMARKS.md, "Roofline"):
//!
//! 1. the clock-mode LIF update's traffic: four `f64` state columns of
//!    `n` neurons read and written once per step (64 bytes and about ten
//!    flops per neuron-step), compiled for AVX2 as the engine's LIF kernel
//!    is, over the CUBA network's 4000 neurons (L2-resident) and over
//!    sizes beyond the caches;
//! 2. a windowed block's emission: random read-modify-writes of `f64`
//!    cells in an L2-resident block (one of `slots` rows per synaptic
//!    event, offsets from a cached `u16` table), as
//!    `DenseTiles::emit` does.
//!
//! Run: `cargo run --release --example roofline`.

use std::time::Instant;

/// One step over the columns: the LIF update's loads, stores and roughly
/// its arithmetic (not its exact model).
#[inline(always)]
fn sweep(cols: &mut [Vec<f64>; 4], a: f64, b: f64) {
    let [v, ie, ii, r] = cols;
    let n = v.len();
    let (ie, ii, r) = (&mut ie[..n], &mut ii[..n], &mut r[..n]);
    for j in 0..n {
        let x = v[j] * a + ie[j] * b + ii[j];
        v[j] = x;
        ie[j] *= a;
        ii[j] *= b;
        r[j] = if r[j] > 0.0 { r[j] - 1.0 } else { r[j] };
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sweep_avx2(cols: &mut [Vec<f64>; 4], a: f64, b: f64) {
    sweep(cols, a, b)
}

fn sweep_best(cols: &mut [Vec<f64>; 4], a: f64, b: f64) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        return unsafe { sweep_avx2(cols, a, b) };
    }
    sweep(cols, a, b)
}

/// Random read-modify-writes: `cells[offset[i] * width + lane]`, `events`
/// in all, over a block of `slots` rows of `width` cells.
fn scatter_add(cells: &mut [f64], offsets: &[u16], width: usize, rounds: usize) {
    for round in 0..rounds {
        let value = 1.0 + round as f64;
        for spike in offsets.chunks_exact(width) {
            for (lane, &d) in spike.iter().enumerate() {
                cells[d as usize * width + lane] += value;
            }
        }
    }
}

fn main() {
    println!("| loop | working set | ns per item | GB/s (reads + writes) |");
    println!("|---|---|---|---|");
    for n in [4000usize, 1 << 20, 1 << 24] {
        let mut cols = [vec![1.0; n], vec![0.5; n], vec![0.25; n], vec![3.0; n]];
        let reps = (400_000_000 / n).max(3);
        sweep_best(&mut cols, 0.99, 0.01);
        let t = Instant::now();
        for _ in 0..reps {
            sweep_best(&mut cols, 0.999, 0.001);
        }
        let s = t.elapsed().as_secs_f64();
        let items = (reps * n) as f64;
        println!(
            "| LIF traffic, {n} neurons | {} KiB | {:.3} (neuron-step) | {:.0} |",
            n * 32 / 1024,
            s / items * 1e9,
            items * 64.0 / s / 1e9
        );
        std::hint::black_box(&cols);
    }
    // A block of 2001 slots x 32 cells (512 KiB) and 4096 spikes' offsets.
    let (slots, width, spikes) = (2001usize, 32usize, 4096usize);
    let mut state = 0x2545_f491_u64;
    let offsets: Vec<u16> = (0..spikes * width)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % slots as u64) as u16
        })
        .collect();
    let mut cells = vec![0.0; slots * width];
    scatter_add(&mut cells, &offsets, width, 1);
    let rounds = 40;
    let t = Instant::now();
    scatter_add(&mut cells, &offsets, width, rounds);
    let s = t.elapsed().as_secs_f64();
    let items = (rounds * spikes * width) as f64;
    println!(
        "| block emission, random cell updates | {} KiB cells + {} KiB offsets | {:.3} (synaptic event) | {:.0} |",
        slots * width * 8 / 1024,
        offsets.len() * 2 / 1024,
        s / items * 1e9,
        items * 18.0 / s / 1e9
    );
    std::hint::black_box(&cells);
}
