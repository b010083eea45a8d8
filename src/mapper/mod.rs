//! The [`Mapper`] interface and its implementations.
//!
//! Every mapper takes the same world description ([`GridSpec`]) and offers
//! `update(points, labels)`, `grid()` (occupancy probability in `[0, 1]`,
//! shape `(nx, ny)`, indexed `[ix, iy]` as documented in
//! [`crate::geometry`]), the raw per-class heatmaps, `reset()`,
//! `memory_bytes()` and save/load of its state.

pub mod decode;
#[macro_use]
mod vsa_kernels;
mod vsa_nufft;
pub mod vsa_ogm;
pub mod vsa_plan;
mod vsa_query;

pub use decode::{decode_grid, entropy_decode};
pub use vsa_ogm::{cell_encoding_phases, TileLayout, VsaOgm, VsaOgmConfig};
pub use vsa_plan::VsaPlan;

use crate::error::{Error, Result};
use crate::geometry::{GridSpec, Scan};
use ndarray::{Array2, ArrayView1, ArrayView2};

pub mod bhm;
pub use bhm::{Bhm, BhmConfig};

/// What an update did with its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UpdateReport {
    /// Points inside the world that entered the map.
    pub accepted: usize,
    /// Points outside the world bounds, dropped (not an error).
    pub dropped_outside: usize,
}

/// Raw per-class heatmaps before the decoder, each of shape `(nx, ny)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmaps {
    /// Evidence for "occupied" (mapper-specific units, documented there).
    pub occupied: Array2<f64>,
    /// Evidence for "free".
    pub empty: Array2<f64>,
}

/// An occupancy grid mapper.
pub trait Mapper: Send {
    /// Short name (`"vsa"`, `"bhm"`, `"spiking"`).
    fn name(&self) -> &'static str;

    /// The world grid this mapper covers.
    fn grid_spec(&self) -> &GridSpec;

    /// Adds a labelled point cloud: `points` of shape `(N, 2)` in world
    /// metres, `labels` of length `N`, 1 = occupied, 0 = free.
    ///
    /// Points outside the world are dropped and counted in the report.
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`] or [`Error::InvalidLabel`] for
    /// bad input; the mapper is then left unchanged.
    fn update(&mut self, points: ArrayView2<f64>, labels: ArrayView1<u8>) -> Result<UpdateReport>;

    /// Adds a scan, keeping its ray structure. The default flattens it with
    /// [`Scan::points`]; mappers may override with an exact shortcut.
    fn update_scan(&mut self, scan: &Scan) -> Result<UpdateReport> {
        scan.validate()?;
        let (points, labels) = scan.points();
        self.update(points.view(), labels.view())
    }

    /// Occupancy probability per cell in `[0, 1]`, shape `(nx, ny)`.
    /// 0.5 where nothing is known.
    fn grid(&mut self) -> Array2<f64>;

    /// The raw per-class heatmaps.
    fn heatmaps(&mut self) -> Heatmaps;

    /// Forgets everything learnt (parameters are kept).
    fn reset(&mut self);

    /// Bytes of map state (the memory a map of this world costs), not
    /// counting caches that can be rebuilt from it.
    fn memory_bytes(&self) -> usize;

    /// Total points dropped as outside the world since the last reset.
    fn dropped_points(&self) -> u64;

    /// Writes the full state (parameters and map) in the versioned format of
    /// [`crate::persist`].
    fn save(&self, w: &mut dyn std::io::Write) -> Result<()>;
}

/// A validated batch: the indices of in-world points, split by class.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ValidatedBatch {
    /// Indices of in-world points with label 1.
    pub occupied: Vec<usize>,
    /// Indices of in-world points with label 0.
    pub empty: Vec<usize>,
    /// Points outside the world.
    pub dropped_outside: usize,
}

/// Checks shapes, finiteness and labels of a batch, and sorts in-world
/// points by class. Shared by all mappers so they reject the same input the
/// same way, before touching any state.
pub fn validate_batch(
    spec: &GridSpec,
    points: ArrayView2<f64>,
    labels: ArrayView1<u8>,
) -> Result<ValidatedBatch> {
    let mut batch = ValidatedBatch::default();
    validate_batch_into(spec, points, labels, &mut batch)?;
    Ok(batch)
}

/// [`validate_batch`] into `batch`, reusing its buffers (cleared first;
/// left empty on an error).
pub fn validate_batch_into(
    spec: &GridSpec,
    points: ArrayView2<f64>,
    labels: ArrayView1<u8>,
    batch: &mut ValidatedBatch,
) -> Result<()> {
    batch.occupied.clear();
    batch.empty.clear();
    batch.dropped_outside = 0;
    if points.ncols() != 2 {
        return Err(Error::Shape(format!(
            "points must have shape (N, 2), got ({}, {})",
            points.nrows(),
            points.ncols()
        )));
    }
    if points.nrows() != labels.len() {
        return Err(Error::Shape(format!(
            "{} points but {} labels",
            points.nrows(),
            labels.len()
        )));
    }
    let non_finite = points.iter().filter(|v| !v.is_finite()).count();
    if non_finite > 0 {
        return Err(Error::NonFinite {
            name: "points",
            count: non_finite,
        });
    }
    if let Some((index, &value)) = labels.iter().enumerate().find(|(_, &l)| l > 1) {
        return Err(Error::InvalidLabel {
            index,
            value: value as f64,
        });
    }
    for (i, row) in points.rows().into_iter().enumerate() {
        if !spec.contains(row[0], row[1]) {
            batch.dropped_outside += 1;
        } else if labels[i] == 1 {
            batch.occupied.push(i);
        } else {
            batch.empty.push(i);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn validation_sorts_points_and_rejects_bad_input() {
        let spec = GridSpec::new([0.0, 4.0, 0.0, 4.0], 1.0).unwrap();
        let pts = array![[0.5, 0.5], [3.5, 1.0], [9.0, 1.0], [1.0, -0.1]];
        let b = validate_batch(&spec, pts.view(), array![1u8, 0, 1, 0].view()).unwrap();
        assert_eq!(
            (b.occupied, b.empty, b.dropped_outside),
            (vec![0], vec![1], 2)
        );
        assert!(matches!(
            validate_batch(&spec, pts.view(), array![1u8, 0].view()),
            Err(Error::Shape(_))
        ));
        assert!(matches!(
            validate_batch(&spec, pts.view(), array![1u8, 0, 2, 0].view()),
            Err(Error::InvalidLabel { index: 2, .. })
        ));
        let nan = array![[f64::NAN, 0.0], [1.0, f64::INFINITY]];
        assert!(matches!(
            validate_batch(&spec, nan.view(), array![1u8, 0].view()),
            Err(Error::NonFinite { count: 2, .. })
        ));
        let wide = ndarray::Array2::<f64>::zeros((2, 3));
        assert!(matches!(
            validate_batch(&spec, wide.view(), array![1u8, 0].view()),
            Err(Error::Shape(_))
        ));
    }
}

pub mod spiking;
pub use spiking::{
    MapperPopulations, PopulationSpikes, SpikeStats, SpikingVsaOgm, SpikingVsaOgmConfig,
};
