//! Maps the standard scene with the exact VSA-OGM and BHM and prints the
//! ROC AUC of each on the observed cells.
//!
//! ```text
//! cargo run --release --example map_scene
//! ```

use spikemap::geometry::GridSpec;
use spikemap::mapper::{Bhm, BhmConfig, Mapper, VsaOgm, VsaOgmConfig};
use spikemap::metrics::roc_auc;
use spikemap::rng::Rng;
use spikemap::scene::Scene;

fn main() -> spikemap::Result<()> {
    let scene = Scene::standard();
    let spec = GridSpec::new(scene.bounds, 1.0)?;
    let mut rng = Rng::new(0);
    let scans = Scene::standard_drive()
        .into_iter()
        .map(|pose| scene.simulate_scan(pose, 180, 12.0, 10, 0.02, &mut rng))
        .collect::<spikemap::Result<Vec<_>>>()?;
    let truth = scene.ground_truth(&spec);
    let seen = Scene::observed_cells(&spec, &scans);

    let vsa = VsaOgm::new(
        spec,
        VsaOgmConfig {
            length_scale_m: 1.0,
            ..VsaOgmConfig::default()
        },
    )?;
    let bhm = Bhm::new(spec, BhmConfig::default())?;
    let mappers: Vec<Box<dyn Mapper>> = vec![Box::new(vsa), Box::new(bhm)];
    for mut mapper in mappers {
        let start = std::time::Instant::now();
        for scan in &scans {
            mapper.update_scan(scan)?;
        }
        let grid = mapper.grid();
        let elapsed = start.elapsed();
        let (mut scores, mut labels) = (Vec::new(), Vec::new());
        for ((cell, &s), &t) in grid.indexed_iter().zip(truth.iter()) {
            if seen[cell] {
                scores.push(s);
                labels.push(t == 1);
            }
        }
        let auc = roc_auc(&scores, &labels).unwrap_or(f64::NAN);
        println!(
            "{:>4}: ROC AUC {auc:.4} on {} observed cells, {} scans in {:.1} ms, {} bytes of map",
            mapper.name(),
            scores.len(),
            scans.len(),
            elapsed.as_secs_f64() * 1e3,
            mapper.memory_bytes()
        );
    }
    Ok(())
}
