//! Every mapper's `update_scan` checks a hand-built [`Scan`] before it
//! reads it: mismatched labels, one-column ends or a huge interpolation
//! are typed errors, never a panic or an aborted allocation, and leave the
//! map as it was.

use ndarray::{array, Array1, Array2};
use spikemap::geometry::{GridSpec, Scan, MAX_INTERPOLATION};
use spikemap::mapper::{
    Bhm, BhmConfig, Mapper, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgm, VsaOgmConfig,
};
use spikemap::Error;

fn mappers() -> Vec<Box<dyn Mapper>> {
    let spec = GridSpec::new([0.0, 40.0, 0.0, 40.0], 1.0).unwrap();
    let small = VsaOgmConfig {
        dim: 64,
        ..VsaOgmConfig::default()
    };
    vec![
        Box::new(VsaOgm::new(spec, small).unwrap()),
        Box::new(Bhm::new(spec, BhmConfig::default()).unwrap()),
        Box::new(SpikingVsaOgm::new(spec, SpikingVsaOgmConfig::from_exact(small)).unwrap()),
    ]
}

fn scan(ends: Array2<f64>, labels: Array1<u8>, interpolation: usize) -> Scan {
    Scan {
        origin: [20.0, 20.0],
        ends,
        end_labels: labels,
        interpolation,
    }
}

#[test]
fn a_hand_built_scan_is_checked_by_every_mapper() {
    let three = array![[21.0, 21.0], [22.0, 20.0], [20.0, 23.0]];
    let cases = [
        ("too few labels", scan(three.clone(), array![1u8], 1)),
        (
            "too many labels",
            scan(three.clone(), array![1u8, 0, 1, 1], 1),
        ),
        (
            "one-column ends",
            scan(array![[21.0], [22.0], [23.0]], array![1u8, 0, 1], 1),
        ),
        ("a label of 7", scan(three.clone(), array![1u8, 7, 1], 1)),
        ("a NaN end", scan(array![[21.0, f64::NAN]], array![1u8], 1)),
        (
            "interpolation + 1 wraps",
            scan(three.clone(), array![1u8, 0, 1], usize::MAX),
        ),
        (
            "a 100 GB scan",
            scan(three.clone(), array![1u8, 0, 1], u32::MAX as usize - 3),
        ),
        (
            "past the per-ray cap",
            scan(three.clone(), array![1u8, 0, 1], MAX_INTERPOLATION + 1),
        ),
    ];
    for mut m in mappers() {
        let fresh = m.grid();
        for (what, bad) in &cases {
            let err = m.update_scan(bad).unwrap_err();
            assert!(
                matches!(
                    err,
                    Error::Shape(_)
                        | Error::NonFinite { .. }
                        | Error::InvalidLabel { .. }
                        | Error::InvalidParameter {
                            name: "interpolation",
                            ..
                        }
                ),
                "{}: {what}: {err}",
                m.name()
            );
            assert_eq!(m.grid(), fresh, "{}: {what} changed the map", m.name());
        }
        let good = scan(three.clone(), array![1u8, 0, 1], MAX_INTERPOLATION / 100);
        assert!(m.update_scan(&good).unwrap().accepted > 0, "{}", m.name());
    }
}
