//! The exact VSA-OGM mapper against a plain implementation, its fast paths
//! against each other, persistence, validation and accuracy.

use ndarray::{Array1, Array2};
use spikemap::geometry::{scan_to_points, AngleConvention, GridSpec, Pose, Scan};
use spikemap::mapper::{entropy_decode, Mapper, VsaOgm, VsaOgmConfig};
use spikemap::metrics::roc_auc;
use spikemap::rng::Rng;
use spikemap::scene::{workloads, Scene};
use spikemap::vsa::{similarity, AxisPair, Fhrr};
use spikemap::Error;
use std::f64::consts::PI;

fn random_points(spec: &GridSpec, n: usize, seed: u64) -> (Array2<f64>, Array1<u8>) {
    let [x0, x1, y0, y1] = spec.bounds();
    let mut rng = Rng::new(seed);
    let mut pts = Array2::zeros((n, 2));
    let mut labels = Array1::zeros(n);
    for i in 0..n {
        pts[[i, 0]] = rng.uniform_range(x0 - 0.3, x1 + 0.3);
        pts[[i, 1]] = rng.uniform_range(y0 - 0.3, y1 + 0.3);
        labels[i] = rng.bernoulli(0.4) as u8;
    }
    (pts, labels)
}

fn rel_diff(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    assert_eq!(a.dim(), b.dim());
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

fn saved(m: &VsaOgm) -> Vec<u8> {
    let mut out = Vec::new();
    m.save(&mut out).unwrap();
    out
}

/// `f` run on a rayon pool of `threads` threads.
fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// Deliberately plain VSA-OGM: explicit real vectors (IFFT of the phasor
/// spectrum), per-tile bundles, per-cell dot products.
fn plain_heatmaps(
    spec: &GridSpec,
    cfg: &VsaOgmConfig,
    points: &Array2<f64>,
    labels: &Array1<u8>,
) -> (Array2<f64>, Array2<f64>) {
    let (nx, ny) = spec.shape();
    let t = cfg.tiles;
    let (qx, qy) = (nx.div_ceil(t), ny.div_ceil(t));
    let res = spec.resolution_m();
    let [x_min, _, y_min, _] = spec.bounds();
    let l = cfg.length_scale_m;
    let f = Fhrr::new(cfg.dim).unwrap();
    let axes = AxisPair::from_seed(cfg.dim, cfg.seed).unwrap();
    let mut mem = vec![vec![vec![0.0; cfg.dim]; t * t]; 2];
    for (i, p) in points.rows().into_iter().enumerate() {
        let (x, y) = (p[0], p[1]);
        if !spec.contains(x, y) {
            continue;
        }
        let ix = ((x - x_min) / res).floor() as usize;
        let iy = ((y - y_min) / res).floor() as usize;
        let (tx, ty) = (ix / qx, iy / qy);
        let xl = (x - x_min) - (tx * qx) as f64 * res;
        let yl = (y - y_min) - (ty * qy) as f64 * res;
        let s = f.encode_point(&axes, xl / l, yl / l).unwrap();
        let class = if labels[i] == 1 { 0 } else { 1 };
        for (m, v) in mem[class][ty * t + tx].iter_mut().zip(&s) {
            *m += v;
        }
    }
    let mut out = [Array2::zeros((nx, ny)), Array2::zeros((nx, ny))];
    for class in 0..2 {
        for ix in 0..nx {
            for iy in 0..ny {
                let (tx, ty) = (ix / qx, iy / qy);
                let m = &mem[class][ty * t + tx];
                let n = m.iter().map(|v| v * v).sum::<f64>().sqrt();
                if n == 0.0 {
                    continue;
                }
                let cx = ((ix - tx * qx) as f64 + 0.5) * res;
                let cy = ((iy - ty * qy) as f64 + 0.5) * res;
                let q = f.encode_point(&axes, cx / l, cy / l).unwrap();
                out[class][[ix, iy]] = similarity(m, &q).unwrap() / n;
            }
        }
    }
    let [occ, emp] = out;
    (occ, emp)
}

#[test]
fn heatmaps_equal_a_plain_implementation() {
    // Non-square grid, tiles that overhang it, even and odd D, and a D
    // with several f32 blocks in the query.
    let spec = GridSpec::new([-1.0, 3.5, 2.0, 5.0], 0.5).unwrap(); // 9 x 6 cells
    for (dim, tiles) in [(64usize, 2usize), (63, 3), (4096, 2)] {
        let cfg = VsaOgmConfig {
            dim,
            length_scale_m: 0.7,
            tiles,
            entropy_radius_cells: [1, 2],
            seed: 4,
        };
        let (pts, labels) = random_points(&spec, 60, 8);
        let mut m = VsaOgm::new(spec, cfg).unwrap();
        let report = m.update(pts.view(), labels.view()).unwrap();
        assert!(report.dropped_outside > 0 && report.accepted > 0);
        let h = m.heatmaps();
        let (occ, emp) = plain_heatmaps(&spec, &cfg, &pts, &labels);
        // The memories and the query run in f32 (products and partial sums;
        // f64 across lane blocks): the documented tolerance is 1e-5 of the
        // heatmap maximum.
        let (e_occ, e_emp) = (rel_diff(&occ, &h.occupied), rel_diff(&emp, &h.empty));
        println!("D = {dim}: relative heatmap error {e_occ:.2e} / {e_emp:.2e}");
        assert!(e_occ < 1e-5, "D = {dim}: {e_occ}");
        assert!(e_emp < 1e-5, "D = {dim}: {e_emp}");
        // Unit-normalised memory: a tile's self-similarity peak is <= 1.
        assert!(h.occupied.iter().all(|v| v.abs() <= 1.0 + 1e-5));
        // The grid is the entropy decoding of these heatmaps.
        let want = entropy_decode(occ.view(), emp.view(), 1, 2);
        assert!(rel_diff(&want, &m.grid()) < 1e-12);
    }
}

fn awkward_scan(spec: &GridSpec) -> Scan {
    // A sensor near the border: some rays leave the world, some are max
    // range, one has zero length; rays cross several tiles.
    let [x0, _, y0, _] = spec.bounds();
    let n = 90;
    let angles: Vec<f64> = (0..n).map(|i| i as f64 * 0.0698).collect();
    let ranges: Vec<f64> = (0..n)
        .map(|i| match i % 5 {
            0 => 20.0,
            1 => 0.0,
            _ => 3.0 + (i as f64 * 0.37) % 9.0,
        })
        .collect();
    scan_to_points(
        &ranges,
        &angles,
        20.0,
        13,
        Pose::new(x0 + 2.3, y0 + 1.1, 0.2),
        AngleConvention::Standard,
    )
    .unwrap()
}

fn max_rel_memory_diff(a: &VsaOgm, b: &VsaOgm) -> f64 {
    let mut worst: f64 = 0.0;
    for occupied in [true, false] {
        for tile in 0..a.layout().n_tiles() {
            let (ar, ai) = a.memory_spectrum(occupied, tile);
            let (br, bi) = b.memory_spectrum(occupied, tile);
            let scale = (ar[0].abs() as f64).max(1.0); // DC bin = number of points
            for (x, y) in ar.iter().chain(ai).zip(br.iter().chain(bi)) {
                worst = worst.max((*x as f64 - *y as f64).abs() / scale);
            }
        }
    }
    worst
}

#[test]
fn ray_shortcut_equals_flattened_points() {
    let (spec, race) = workloads::race_car();
    let cfg = VsaOgmConfig {
        dim: 1000,
        length_scale_m: 1.0,
        tiles: 8,
        entropy_radius_cells: [1, 1],
        seed: 1,
    };
    let awkward = awkward_scan(&spec);
    let mut no_interp = awkward.clone();
    no_interp.interpolation = 0;
    // M = 1: end points derived from the free points' phasors by doubling.
    let mut one_interp = awkward.clone();
    one_interp.interpolation = 1;
    let mut race_one = race.clone();
    race_one.interpolation = 1;
    for scan in [&race, &awkward, &no_interp, &one_interp, &race_one] {
        let mut rays = VsaOgm::new(spec, cfg).unwrap();
        let mut flat = VsaOgm::new(spec, cfg).unwrap();
        let r1 = rays.update_scan(scan).unwrap();
        let (p, l) = scan.points();
        let r2 = flat.update(p.view(), l.view()).unwrap();
        assert_eq!(r1, r2);
        assert_eq!(rays.dropped_points(), flat.dropped_points());
        // Both paths add f32 terms (run sums vs single points) to f32
        // memories: equal to the f32 rounding of the terms, ~1e-7 of the
        // point count per bin (documented in vsa_kernels). At M = 1 most end
        // points are derived by doubling their free point's phasor, which
        // doubles its phase rounding (up to 2 (|theta| 2^-23 + 2e-7) per
        // term, |theta| <= pi 26 m / 1 m here): memories of a few such points
        // differ by a few 1e-6 of their count.
        // (The f32 memories add a rounding of ~2^-24 of their magnitude per
        // flushed partial sum: 2.3e-6 measured on the race-car scan.)
        let tol = if scan.interpolation == 1 { 1e-5 } else { 3e-6 };
        let diff = max_rel_memory_diff(&rays, &flat);
        println!("M = {}: memory difference {diff:.2e}", scan.interpolation);
        assert!(diff < tol, "memory differs by {diff}");
        let tol = tol / 2.0;
        assert!(rel_diff(&flat.heatmaps().occupied, &rays.heatmaps().occupied) < tol);
        assert!(rel_diff(&flat.heatmaps().empty, &rays.heatmaps().empty) < tol);
    }
    assert!(awkward
        .points()
        .0
        .rows()
        .into_iter()
        .any(|r| !spec.contains(r[0], r[1])));
}

/// Largest difference, over tiles, classes and bins, between the memories
/// of `m` and the f64 sums of `points` (in units of the memory's point
/// count).
fn max_memory_error_vs_f64(m: &VsaOgm, points: &Array2<f64>, labels: &Array1<u8>) -> f64 {
    let k = m.memory_spectrum(true, 0).0.len();
    let l = m.config().length_scale_m;
    let n_tiles = m.layout().n_tiles();
    let mut exact = vec![vec![(0.0f64, 0.0f64); k]; 2 * n_tiles];
    let mut count = vec![0usize; 2 * n_tiles];
    for (row, &label) in points.rows().into_iter().zip(labels) {
        if let Some((tile, x, y)) = m.layout().locate(row[0], row[1]) {
            let g = if label == 1 { tile } else { n_tiles + tile };
            count[g] += 1;
            for (b, e) in exact[g].iter_mut().enumerate() {
                let (s, c) = ((m.axes().x[b] * x + m.axes().y[b] * y) / l).sin_cos();
                e.0 += c;
                e.1 += s;
            }
        }
    }
    let mut worst: f64 = 0.0;
    for g in 0..2 * n_tiles {
        let (re, im) = m.memory_spectrum(g < n_tiles, g % n_tiles);
        for (b, &(er, ei)) in exact[g].iter().enumerate() {
            let err = (re[b] as f64 - er).abs().max((im[b] as f64 - ei).abs());
            worst = worst.max(err / count[g].max(1) as f64);
        }
    }
    worst
}

#[test]
fn dense_scans_equal_f64_sums() {
    // The race-car scan (22 680 points, summed by the non-uniform FFT) in
    // the 100 m world (13 m tiles, cut into sub-tiles) and in a 24 x 29 m
    // world (3 x 4 m tiles, the procedural track's size), and the sparse
    // MarsExplorer scan (ray sums): memories within the accuracy contract
    // of the module docs (1e-6 of the point count) of the f64 sums.
    let (spec, race) = workloads::race_car();
    let small = GridSpec::new([38.0, 62.0, 36.0, 65.0], 1.0).unwrap();
    let cfg = VsaOgmConfig {
        dim: 1000,
        seed: 1,
        ..VsaOgmConfig::race_car()
    };
    let (mars_spec, mars) = workloads::mars_explorer();
    for (name, spec, scan, cfg) in [
        ("race car, 100 m", spec, &race, cfg),
        ("race car, 24 x 29 m", small, &race, cfg),
        ("MarsExplorer", mars_spec, &mars, VsaOgmConfig::default()),
    ] {
        let mut m = VsaOgm::new(spec, cfg).unwrap();
        m.update_scan(scan).unwrap();
        let (p, l) = scan.points();
        let err = max_memory_error_vs_f64(&m, &p, &l);
        println!("{name}: memory error {err:.2e} of the point count");
        assert!(err < 1e-6, "{name}: {err}");
        // The spread runs per group and the interpolation per chunk of
        // bins in parallel: same state at any thread count.
        let run = |threads: usize| {
            on_threads(threads, || {
                let mut m = VsaOgm::new(spec, cfg).unwrap();
                m.update_scan(scan).unwrap();
                (saved(&m), m.grid())
            })
        };
        assert!(run(1) == run(2), "{name}: 1 and 2 threads differ");
    }
}

#[test]
fn a_dense_scan_wholly_outside_the_world_is_dropped_and_counted() {
    // The race-car scan (dense: the non-uniform FFT's size) over a world
    // that holds none of its points.
    let (_, race) = workloads::race_car();
    let far = GridSpec::new([-200.0, -180.0, -200.0, -180.0], 1.0).unwrap();
    let cfg = VsaOgmConfig {
        dim: 512,
        ..VsaOgmConfig::race_car()
    };
    let mut m = VsaOgm::new(far, cfg).unwrap();
    let fresh = m.grid();
    let report = m.update_scan(&race).unwrap();
    let (points, _) = race.points();
    assert_eq!(report.accepted, 0);
    assert_eq!(report.dropped_outside, points.nrows());
    assert_eq!(m.dropped_points(), points.nrows() as u64);
    assert_eq!(m.grid(), fresh);
}

#[test]
fn random_dense_scans_equal_f64_sums() {
    // Dense scans (1080 rays, M = 20, as the race car) from random poses in
    // worlds of random size and tiling, with rays that leave the world and
    // end points on tile edges: the non-uniform FFT keeps the accuracy
    // contract wherever the points fall.
    let mut rng = Rng::new(17);
    for case in 0..6 {
        let (w, h) = (rng.uniform_range(8.0, 60.0), rng.uniform_range(8.0, 60.0));
        let spec = GridSpec::new([0.0, w, 0.0, h], 1.0).unwrap();
        let cfg = VsaOgmConfig {
            dim: 600 + 200 * case,
            length_scale_m: rng.uniform_range(0.7, 3.0),
            tiles: 1 + case % 4,
            seed: case as u64,
            ..VsaOgmConfig::race_car()
        };
        let pose = Pose::new(rng.uniform_range(0.0, w), rng.uniform_range(0.0, h), 1.3);
        let n = 1080;
        let angles: Vec<f64> = (0..n).map(|i| i as f64 * 2.0 * PI / n as f64).collect();
        let ranges: Vec<f64> = (0..n)
            .map(|i| match i % 7 {
                0 => 30.0,                            // max range: free points only
                1 => 0.5 * (i as f64 / 10.0).floor(), // on cell and tile edges
                _ => rng.uniform_range(0.2, 30.0),
            })
            .collect();
        let scan =
            scan_to_points(&ranges, &angles, 30.0, 20, pose, AngleConvention::Standard).unwrap();
        let mut m = VsaOgm::new(spec, cfg).unwrap();
        m.update_scan(&scan).unwrap();
        let (p, l) = scan.points();
        let err = max_memory_error_vs_f64(&m, &p, &l);
        assert!(
            err < 1e-6,
            "case {case} ({w:.1} x {h:.1} m, {cfg:?}): {err}"
        );
    }
}

#[test]
fn mars_explorer_scan_equals_flattened_points() {
    // M = 1 with most free points and end points sharing tiles: the end
    // points are derived by doubling (see `vsa_kernels`).
    let (spec, scan) = workloads::mars_explorer();
    let mut rays = VsaOgm::new(spec, VsaOgmConfig::default()).unwrap();
    let mut flat = VsaOgm::new(spec, VsaOgmConfig::default()).unwrap();
    assert_eq!(scan.interpolation, 1);
    let r1 = rays.update_scan(&scan).unwrap();
    let (p, l) = scan.points();
    assert_eq!(r1, flat.update(p.view(), l.view()).unwrap());
    let diff = max_rel_memory_diff(&rays, &flat);
    println!("memory difference {diff:.2e}");
    assert!(diff < 2e-6, "memory differs by {diff}");
    assert!(rel_diff(&flat.heatmaps().occupied, &rays.heatmaps().occupied) < 1e-6);
    assert!(rel_diff(&flat.heatmaps().empty, &rays.heatmaps().empty) < 1e-6);
}

#[test]
fn two_batches_equal_one_and_threads_do_not_matter() {
    let spec = GridSpec::new([0.0, 12.0, 0.0, 10.0], 0.5).unwrap();
    let cfg = VsaOgmConfig {
        dim: 700,
        length_scale_m: 1.2,
        tiles: 3,
        ..VsaOgmConfig::default()
    };
    let (pts, labels) = random_points(&spec, 400, 2);
    let mut one = VsaOgm::new(spec, cfg).unwrap();
    one.update(pts.view(), labels.view()).unwrap();
    let mut two = VsaOgm::new(spec, cfg).unwrap();
    let cut = 150;
    two.update(
        pts.slice(ndarray::s![..cut, ..]),
        labels.slice(ndarray::s![..cut]),
    )
    .unwrap();
    two.grid(); // a query in between must not change anything
    two.update(
        pts.slice(ndarray::s![cut.., ..]),
        labels.slice(ndarray::s![cut..]),
    )
    .unwrap();
    assert_eq!(one.heatmaps(), two.heatmaps());
    assert_eq!(one.grid(), two.grid());

    let scan = awkward_scan(&spec);
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut m = VsaOgm::new(spec, cfg).unwrap();
            m.update(pts.view(), labels.view()).unwrap();
            m.update_scan(&scan).unwrap();
            (saved(&m), m.grid(), m.heatmaps())
        })
    };
    assert_eq!(run(1), run(2));
    // A job big enough to be split over the threads (the race car scan).
    let (race_spec, race) = workloads::race_car();
    // Also at M = 1 (end points derived by doubling).
    let mut race_one = race.clone();
    race_one.interpolation = 1;
    let run_race = |threads: usize| {
        on_threads(threads, || {
            let mut m = VsaOgm::new(race_spec, VsaOgmConfig { dim: 1000, ..cfg }).unwrap();
            m.update_scan(&race).unwrap();
            let mut m1 = VsaOgm::new(race_spec, VsaOgmConfig { dim: 1000, ..cfg }).unwrap();
            m1.update_scan(&race_one).unwrap();
            (saved(&m), saved(&m1))
        })
    };
    let one = run_race(1);
    assert_eq!(one, run_race(2));
    assert_eq!(one, run_race(3));
}

#[test]
fn save_load_round_trip_and_corrupt_files() {
    let spec = GridSpec::new([0.0, 10.0, 0.0, 8.0], 0.5).unwrap();
    let cfg = VsaOgmConfig {
        dim: 256,
        length_scale_m: 0.9,
        tiles: 2,
        entropy_radius_cells: [2, 3],
        seed: 77,
    };
    let (pts, labels) = random_points(&spec, 200, 5);
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    m.update(pts.view(), labels.view()).unwrap();
    let bytes = saved(&m);
    let mut back = VsaOgm::load(&mut bytes.as_slice()).unwrap();
    assert_eq!(back.config(), &cfg);
    assert_eq!(back.grid_spec(), &spec);
    assert_eq!(back.dropped_points(), m.dropped_points());
    assert_eq!(back.grid(), m.grid());
    assert_eq!(back.heatmaps(), m.heatmaps());
    // Both continue identically.
    let (more, more_l) = random_points(&spec, 50, 6);
    m.update(more.view(), more_l.view()).unwrap();
    back.update(more.view(), more_l.view()).unwrap();
    assert_eq!(saved(&back), saved(&m));

    let fail = |b: &[u8]| VsaOgm::load(&mut &b[..]).unwrap_err();
    assert!(matches!(
        fail(&bytes[..bytes.len() - 9]),
        Error::StateFormat(_)
    ));
    let mut flipped = bytes.clone();
    let i = bytes.len() / 2;
    flipped[i] ^= 0x40;
    assert!(matches!(fail(&flipped), Error::StateFormat(_)));
    assert!(matches!(fail(b"not a state file"), Error::StateFormat(_)));
    // A valid file of another kind.
    let mut other = Vec::new();
    spikemap::persist::StateWriter::new()
        .u64(1)
        .finish("Bhm", 1, &mut other)
        .unwrap();
    assert!(matches!(fail(&other), Error::StateFormat(_)));
    // A well-formed file whose memory does not fit its parameters.
    let mut w = spikemap::persist::StateWriter::new();
    w.f64s(&spec.bounds())
        .f64(0.5)
        .u64(256)
        .f64(0.9)
        .u64(2)
        .u64(2)
        .u64(3)
        .u64(77)
        .u64(0)
        .bytes(&[0; 8])
        .f64s(&[0.0; 10]);
    let mut mismatched = Vec::new();
    w.finish("VsaOgm", 1, &mut mismatched).unwrap();
    assert!(matches!(fail(&mismatched), Error::StateFormat(_)));
    // Invalid stored parameters are a format error, not a parameter error.
    let mut w = spikemap::persist::StateWriter::new();
    w.f64s(&spec.bounds())
        .f64(0.5)
        .u64(1)
        .f64(0.9)
        .u64(2)
        .u64(2)
        .u64(3)
        .u64(77)
        .u64(0)
        .bytes(&[0; 8])
        .f64s(&[]);
    let mut invalid = Vec::new();
    w.finish("VsaOgm", 1, &mut invalid).unwrap();
    assert!(matches!(fail(&invalid), Error::StateFormat(_)));
}

#[test]
fn a_loaded_memory_beyond_any_runs_magnitude_is_refused() {
    // 3e38 per value (finite in f32) loaded, and every heatmap was NaN.
    use spikemap::persist::{StateReader, StateWriter};
    let spec = GridSpec::new([0.0, 8.0, 0.0, 8.0], 1.0).unwrap();
    let cfg = VsaOgmConfig {
        dim: 64,
        tiles: 2,
        ..VsaOgmConfig::default()
    };
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    let (pts, labels) = random_points(&spec, 20, 3);
    m.update(pts.view(), labels.view()).unwrap();
    let bytes = saved(&m);
    let with_memory = |value: Option<f64>| {
        let mut rd = StateReader::open(&mut bytes.as_slice(), "VsaOgm", 1).unwrap();
        let mut w = StateWriter::new();
        w.f64s(&rd.f64s().unwrap())
            .f64(rd.f64().unwrap())
            .u64(rd.u64().unwrap());
        w.f64(rd.f64().unwrap());
        for _ in 0..5 {
            w.u64(rd.u64().unwrap());
        }
        w.bytes(&rd.bytes().unwrap());
        let memory: Vec<f64> = rd
            .f64s()
            .unwrap()
            .iter()
            .map(|&v| value.unwrap_or(v))
            .collect();
        w.f64s(&memory);
        let mut out = Vec::new();
        w.finish("VsaOgm", 1, &mut out).unwrap();
        VsaOgm::load(&mut out.as_slice())
    };
    assert_eq!(with_memory(None).unwrap().heatmaps(), m.heatmaps());
    for v in [3e38, -3.4e38, 1e16] {
        assert!(
            matches!(with_memory(Some(v)), Err(Error::StateFormat(_))),
            "{v}"
        );
    }
    let big = with_memory(Some(1e14)).unwrap().heatmaps();
    assert!(big.occupied.iter().all(|h| h.is_finite()));
}

#[test]
fn bad_input_is_rejected_and_leaves_the_mapper_unchanged() {
    let spec = GridSpec::new([0.0, 10.0, 0.0, 10.0], 1.0).unwrap();
    let cfg = VsaOgmConfig {
        dim: 128,
        ..VsaOgmConfig::default()
    };
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    let (pts, labels) = random_points(&spec, 40, 1);
    m.update(pts.view(), labels.view()).unwrap();
    let before = saved(&m);
    let grid = m.grid();
    let mut nan = pts.clone();
    nan[[3, 1]] = f64::NAN;
    assert!(matches!(
        m.update(nan.view(), labels.view()),
        Err(Error::NonFinite { .. })
    ));
    let mut bad_labels = labels.clone();
    bad_labels[5] = 2;
    assert!(matches!(
        m.update(pts.view(), bad_labels.view()),
        Err(Error::InvalidLabel { index: 5, .. })
    ));
    assert!(matches!(
        m.update(pts.view(), labels.slice(ndarray::s![..3])),
        Err(Error::Shape(_))
    ));
    let mut scan = awkward_scan(&spec);
    scan.ends[[2, 0]] = f64::INFINITY;
    assert!(matches!(m.update_scan(&scan), Err(Error::NonFinite { .. })));
    let mut scan = awkward_scan(&spec);
    scan.end_labels[0] = 7;
    assert!(matches!(
        m.update_scan(&scan),
        Err(Error::InvalidLabel { .. })
    ));
    let mut scan = awkward_scan(&spec);
    scan.end_labels = Array1::zeros(3);
    assert!(matches!(m.update_scan(&scan), Err(Error::Shape(_))));
    assert_eq!(saved(&m), before);
    assert_eq!(m.grid(), grid);
}

#[test]
fn parameters_are_validated() {
    let spec = GridSpec::new([0.0, 10.0, 0.0, 6.0], 1.0).unwrap();
    let ok = VsaOgmConfig::default();
    let bad = [
        VsaOgmConfig { dim: 1, ..ok },
        VsaOgmConfig {
            length_scale_m: 0.0,
            ..ok
        },
        VsaOgmConfig {
            length_scale_m: f64::NAN,
            ..ok
        },
        VsaOgmConfig {
            length_scale_m: f64::INFINITY,
            ..ok
        },
        VsaOgmConfig { tiles: 0, ..ok },
        VsaOgmConfig { tiles: 7, ..ok },
        VsaOgmConfig {
            entropy_radius_cells: [1, 65],
            ..ok
        },
        VsaOgmConfig { dim: 1 << 30, ..ok },
        VsaOgmConfig {
            length_scale_m: 1e-6,
            ..ok
        },
    ];
    for cfg in bad {
        assert!(
            matches!(VsaOgm::new(spec, cfg), Err(Error::InvalidParameter { .. })),
            "{cfg:?}"
        );
    }
    assert!(VsaOgm::new(spec, VsaOgmConfig { tiles: 6, ..ok }).is_ok());
}

#[test]
fn fresh_reset_seed_and_bookkeeping() {
    let (spec, scan) = workloads::mars_explorer();
    let cfg = VsaOgmConfig::default();
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    assert_eq!(m.name(), "vsa");
    // The paper's 0.52 MB: two f32 memories of D reals per tile.
    assert_eq!(m.memory_bytes(), 2 * 16 * 4096 * 4);
    assert_eq!(m.memory_bytes(), 524_288);
    let race = VsaOgm::new(workloads::race_car().0, VsaOgmConfig::race_car()).unwrap();
    assert_eq!(race.memory_bytes(), 5_120_000);
    assert!(m.grid().iter().all(|&p| p == 0.5));
    m.update_scan(&scan).unwrap();
    let g = m.grid();
    assert!(g.iter().any(|&p| p != 0.5));
    assert!(g.iter().all(|&p| (0.0..=1.0).contains(&p)));
    let pts = ndarray::array![[-1.0, 3.0], [100.0, 2.0], [2.0, 2.0]];
    let rep = m
        .update(pts.view(), ndarray::array![1u8, 0, 1].view())
        .unwrap();
    assert_eq!(
        (rep.accepted, rep.dropped_outside, m.dropped_points()),
        (1, 2, 2)
    );
    m.reset();
    assert_eq!(m.dropped_points(), 0);
    assert!(m.grid().iter().all(|&p| p == 0.5));
    assert!(m.heatmaps().occupied.iter().all(|&h| h == 0.0));
    m.update_scan(&scan).unwrap();
    assert_eq!(m.grid(), g, "reset must forget everything");

    let mut same = VsaOgm::new(spec, cfg).unwrap();
    same.update_scan(&scan).unwrap();
    assert_eq!(same.grid(), g);
    let mut other = VsaOgm::new(spec, VsaOgmConfig { seed: 1, ..cfg }).unwrap();
    other.update_scan(&scan).unwrap();
    assert_ne!(other.axes().x, m.axes().x);
    assert_ne!(other.heatmaps(), m.heatmaps());
    // Public layout helpers agree with the grid convention.
    let lay = m.layout();
    assert_eq!((lay.q_x(), lay.q_y(), lay.n_tiles()), (10, 10, 16));
    assert_eq!(lay.locate(23.5, 7.25), Some((2, 3.5, 7.25)));
    assert_eq!(lay.tile_origin_m(2, 1), (20.0, 10.0));
    let (tile, ph) = m.point_phases(23.5, 7.25).unwrap();
    assert_eq!(tile, 2);
    assert!((ph[5] - (m.axes().x[5] * 3.5 + m.axes().y[5] * 7.25) / 3.0).abs() < 1e-12);
    assert_eq!(m.cell_phases_x().dim(), (10, 2049));
}

/// Standard drive: 180 rays, 12 m range, M = 24 (0.5 m spacing).
fn drive_scans() -> (GridSpec, Scene, Vec<Scan>) {
    let scene = Scene::standard();
    let spec = GridSpec::new(scene.bounds, 1.0).unwrap();
    let mut rng = Rng::new(0);
    let scans = Scene::standard_drive()
        .into_iter()
        .map(|p| {
            scene
                .simulate_scan(p, 180, 12.0, 24, 0.0, &mut rng)
                .unwrap()
        })
        .collect();
    (spec, scene, scans)
}

fn auc_on_observed(scores: &Array2<f64>, truth: &Array2<u8>, seen: &Array2<bool>) -> f64 {
    let (mut s, mut l) = (Vec::new(), Vec::new());
    for ((v, t), o) in scores.iter().zip(truth.iter()).zip(seen.iter()) {
        if *o {
            s.push(*v);
            l.push(*t == 1);
        }
    }
    roc_auc(&s, &l).unwrap()
}

/// AUC of the entropy decoder and of the raw occupied - empty heatmap.
fn drive_aucs(length_scale_m: f64) -> (f64, f64) {
    let (spec, scene, scans) = drive_scans();
    let cfg = VsaOgmConfig {
        dim: 4096,
        length_scale_m,
        tiles: 4,
        entropy_radius_cells: [1, 1],
        seed: 0,
    };
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    for s in &scans {
        m.update_scan(s).unwrap();
    }
    let truth = scene.ground_truth(&spec);
    let seen = Scene::observed_cells(&spec, &scans);
    let h = m.heatmaps();
    let raw = &h.occupied - &h.empty;
    (
        auc_on_observed(&m.grid(), &truth, &seen),
        auc_on_observed(&raw, &truth, &seen),
    )
}

/// Measured (D = 4096, 4 tiles, radii 1/1, seed 0, 180 rays, 12 m, M = 24;
/// recorded in BENCHMARKS.md): l = 1 m: entropy decoder 0.9673, raw
/// occupied - empty 0.9669; l = 3 m: entropy 0.8104, raw 0.9485 (with beams
/// ending 1e-6 m inside the surface, as on main since 122efab: 0.9697,
/// 0.9665, 0.8263, 0.9512). At l = 3 the
/// kernel is wider than most obstacles and the entropy decoder loses more
/// than the raw difference does.
#[test]
fn standard_drive_is_mapped_accurately() {
    let (entropy_l1, raw_l1) = drive_aucs(1.0);
    let (entropy_l3, raw_l3) = drive_aucs(3.0);
    println!("AUC l=1: entropy {entropy_l1:.4}, raw {raw_l1:.4}; l=3: entropy {entropy_l3:.4}, raw {raw_l3:.4}");
    assert!(entropy_l1 >= 0.95, "entropy decoder AUC {entropy_l1}");
    assert!(raw_l1 >= 0.95, "raw heatmap AUC {raw_l1}");
    // A wider kernel blurs thin walls: both scores degrade, the raw one less.
    assert!(entropy_l3 < entropy_l1 && raw_l3 > entropy_l3);
}

/// The accuracy contract of the f32 memories on the standard drive (l = 1
/// m, 14 scans, ~63 000 points): heatmaps within 1e-5 of their maximum of
/// the plain f64 implementation, and the ROC AUC of the decoded grid equal
/// to the f64 reference's to 3 digits.
#[test]
fn f32_memories_keep_the_f64_accuracy_on_the_standard_drive() {
    let (spec, scene, scans) = drive_scans();
    let cfg = VsaOgmConfig {
        dim: 4096,
        length_scale_m: 1.0,
        tiles: 4,
        entropy_radius_cells: [1, 1],
        seed: 0,
    };
    let mut m = VsaOgm::new(spec, cfg).unwrap();
    let mut points = Vec::new();
    let mut labels = Vec::new();
    for s in &scans {
        m.update_scan(s).unwrap();
        let (p, l) = s.points();
        points.extend(p.iter().copied());
        labels.extend(l.iter().copied());
    }
    let n = labels.len();
    let points = Array2::from_shape_vec((n, 2), points).unwrap();
    let labels = Array1::from(labels);
    let (occ, emp) = plain_heatmaps(&spec, &cfg, &points, &labels);
    let h = m.heatmaps();
    let (e_occ, e_emp) = (rel_diff(&occ, &h.occupied), rel_diff(&emp, &h.empty));
    let truth = scene.ground_truth(&spec);
    let seen = Scene::observed_cells(&spec, &scans);
    let auc_f32 = auc_on_observed(&m.grid(), &truth, &seen);
    let auc_f64 = auc_on_observed(&entropy_decode(occ.view(), emp.view(), 1, 1), &truth, &seen);
    println!(
        "standard drive, {n} points: heatmap error {e_occ:.2e} / {e_emp:.2e}, \
         AUC f32 {auc_f32:.5} vs f64 {auc_f64:.5}"
    );
    assert!(e_occ < 1e-5 && e_emp < 1e-5, "{e_occ} / {e_emp}");
    assert!((auc_f32 - auc_f64).abs() < 5e-4, "{auc_f32} vs {auc_f64}");
}

#[test]
fn far_reaching_rays_and_tiles_too_large_for_f32() {
    // Rays of 1e6 m: runs of single points whose phases are tile-local, so
    // the f32 ray path still applies and matches the flattened points.
    let spec = GridSpec::new([0.0, 10.0, 0.0, 10.0], 1.0).unwrap();
    let scan = scan_to_points(
        &[3.0, 1e6, 2.0],
        &[0.0, 1.0, 2.0],
        2e6,
        500,
        Pose::new(5.0, 5.0, 0.0),
        AngleConvention::Standard,
    )
    .unwrap();
    let cfg = VsaOgmConfig {
        dim: 64,
        length_scale_m: 0.5,
        tiles: 2,
        ..VsaOgmConfig::default()
    };
    let (p, l) = scan.points();
    let mut rays = VsaOgm::new(spec, cfg).unwrap();
    let mut flat = VsaOgm::new(spec, cfg).unwrap();
    let r1 = rays.update_scan(&scan).unwrap();
    let r2 = flat.update(p.view(), l.view()).unwrap();
    assert_eq!(r1, r2);
    assert!(r1.dropped_outside > 0);
    assert!(max_rel_memory_diff(&rays, &flat) < 2e-6);
    // With l = 0.02 m a 5 m tile spans pi (5 + 5) / 0.02 = 1571 rad of
    // phase, beyond the f32 kernel's range: both updates use the f64
    // per-point path, so they agree bit for bit, and match the plain
    // implementation.
    let cfg = VsaOgmConfig {
        length_scale_m: 0.02,
        ..cfg
    };
    let mut rays = VsaOgm::new(spec, cfg).unwrap();
    let mut flat = VsaOgm::new(spec, cfg).unwrap();
    assert_eq!(rays.update_scan(&scan).unwrap(), r1);
    flat.update(p.view(), l.view()).unwrap();
    assert_eq!(saved(&rays), saved(&flat));
    let (occ, emp) = plain_heatmaps(&spec, &cfg, &p, &l);
    let h = rays.heatmaps();
    let (e_occ, e_emp) = (rel_diff(&occ, &h.occupied), rel_diff(&emp, &h.empty));
    println!("f64 path against the plain implementation: {e_occ:.2e} / {e_emp:.2e}");
    assert!(e_occ < 1e-5 && e_emp < 1e-5);
}

/// One read-only plan serves many maps: maps on a shared plan are
/// independent and equal to maps built on their own.
#[test]
fn maps_share_one_plan() {
    use spikemap::mapper::VsaPlan;
    use std::sync::Arc;
    fn send_sync<T: Send + Sync>() {}
    send_sync::<VsaPlan>();
    let spec = GridSpec::new([0.0, 12.0, 0.0, 9.0], 0.5).unwrap();
    let cfg = VsaOgmConfig {
        dim: 256,
        tiles: 3,
        ..VsaOgmConfig::default()
    };
    let plan = Arc::new(VsaPlan::new(spec, cfg).unwrap());
    let (mut a, mut b) = (
        VsaOgm::with_plan(plan.clone()),
        VsaOgm::with_plan(plan.clone()),
    );
    assert!(Arc::ptr_eq(a.plan(), b.plan()));
    let (pa, la) = random_points(&spec, 80, 1);
    let (pb, lb) = random_points(&spec, 80, 2);
    a.update(pa.view(), la.view()).unwrap();
    b.update(pb.view(), lb.view()).unwrap();
    let mut own = VsaOgm::new(spec, cfg).unwrap();
    own.update(pa.view(), la.view()).unwrap();
    assert_eq!(a.grid(), own.grid());
    assert_eq!(saved(&a), saved(&own));
    assert_ne!(a.grid(), b.grid());
    // A bad plan is refused with the mapper's own error.
    let bad = VsaOgmConfig { dim: 1, ..cfg };
    assert!(matches!(
        VsaPlan::new(spec, bad),
        Err(Error::InvalidParameter { .. })
    ));
}
