//! Raw MarsExplorer step throughput (no mapper): random actions, reset on
//! episode end, at the paper's three levels. Target: >= 50,000 steps/s.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use spikemap::envs::{Action, MarsConfig, MarsExplorer};
use spikemap::rng::Rng;

const STEPS: u64 = 10_000;

fn run(env: &mut MarsExplorer, rng: &mut Rng, obs: &mut [f32], episode: &mut u64) {
    for _ in 0..STEPS {
        let a = Action::from_index(rng.below(4) as i64).expect("0..4");
        let out = env.step(a).expect("episode running");
        // The observation is what a policy would read each step.
        env.write_observation(obs).expect("sized");
        if out.terminated || out.truncated {
            *episode += 1;
            env.reset(*episode);
        }
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("mars_env_step");
    group.throughput(Throughput::Elements(STEPS));
    for level in [1, 5, 10] {
        let cfg = MarsConfig::level(level).expect("paper level");
        let n = cfg.size * cfg.size;
        group.bench_function(format!("level{level}"), |b| {
            b.iter_batched(
                || {
                    let mut env = MarsExplorer::new(cfg.clone()).expect("valid config");
                    env.reset(0);
                    (env, Rng::new(1), vec![0.0f32; n], 0u64)
                },
                |(mut env, mut rng, mut obs, mut episode)| {
                    run(&mut env, &mut rng, &mut obs, &mut episode)
                },
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
