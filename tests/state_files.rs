//! Crafted state files: valid files of every mapper with payload fields
//! overwritten by hostile values and the checksum recomputed, so that the
//! loaders' own checks (not the checksum) must hold. A loader returns an
//! error or a mapper that survives an update with finite probabilities; it
//! never panics, and nothing after the checksum is accepted.

mod common;

use common::peak_bytes;
use ndarray::array;
use proptest::prelude::*;
use spikemap::geometry::GridSpec;
use spikemap::mapper::{
    Bhm, BhmConfig, Mapper, SpikingVsaOgm, SpikingVsaOgmConfig, VsaOgm, VsaOgmConfig,
};
use spikemap::Error;

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// `(header up to and including the length field, payload)` of a state file.
fn split(file: &[u8]) -> (Vec<u8>, Vec<u8>) {
    let kind_len = u32::from_le_bytes(file[8..12].try_into().unwrap()) as usize;
    let head = 12 + kind_len + 4 + 8;
    let len = u64::from_le_bytes(file[head - 8..head].try_into().unwrap()) as usize;
    (file[..head].to_vec(), file[head..head + len].to_vec())
}

/// A state file with `payload` behind `head` (length and checksum fixed).
fn reseal(head: &[u8], payload: &[u8]) -> Vec<u8> {
    let mut out = head[..head.len() - 8].to_vec();
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&fnv1a64(payload).to_le_bytes());
    out
}

fn spec() -> GridSpec {
    GridSpec::new([0.0, 8.0, 0.0, 8.0], 1.0).unwrap()
}

fn vsa_config() -> VsaOgmConfig {
    VsaOgmConfig {
        dim: 64,
        length_scale_m: 2.0,
        tiles: 2,
        entropy_radius_cells: [1, 1],
        seed: 3,
    }
}

/// A saved, already updated mapper of each kind.
fn saved(kind: usize) -> Vec<u8> {
    let pts = array![[2.5, 2.5], [5.5, 6.5]];
    let labels = array![1u8, 0];
    let mut m: Box<dyn Mapper> = match kind {
        0 => Box::new(VsaOgm::new(spec(), vsa_config()).unwrap()),
        1 => Box::new(Bhm::new(spec(), BhmConfig::default()).unwrap()),
        2 => Box::new(
            Bhm::new(
                spec(),
                BhmConfig {
                    full_covariance: true,
                    hinge_spacing_m: 2.0,
                    ..BhmConfig::default()
                },
            )
            .unwrap(),
        ),
        _ => Box::new(
            SpikingVsaOgm::new(spec(), SpikingVsaOgmConfig::from_exact(vsa_config())).unwrap(),
        ),
    };
    m.update(pts.view(), labels.view()).unwrap();
    let mut out = Vec::new();
    m.save(&mut out).unwrap();
    out
}

fn load(kind: usize, file: &[u8]) -> Result<Box<dyn Mapper>, Error> {
    let r = &mut &file[..];
    Ok(match kind {
        0 => Box::new(VsaOgm::load(r)?),
        1 | 2 => Box::new(Bhm::load(r)?),
        _ => Box::new(SpikingVsaOgm::load(r)?),
    })
}

/// Hostile 8-byte values: sizes, flags and the f64 values that break
/// arithmetic.
fn hostile() -> impl Strategy<Value = u64> {
    prop_oneof![
        Just(0u64),
        Just(1),
        Just(2),
        Just(u64::MAX),
        Just(1 << 63),
        Just(1 << 33),
        0u64..100_000,
        any::<u64>(),
        prop_oneof![
            Just(5e-324f64),
            Just(f64::MIN_POSITIVE),
            Just(1e-300),
            Just(-1.0),
            Just(0.0),
            Just(-0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e300),
            Just(1e17),
            Just(1e-10),
        ]
        .prop_map(f64::to_bits),
    ]
}

/// Every one of the first header words at its largest value, in turn (the
/// counters of dropped and seen points among them: an update must not
/// overflow them).
#[test]
fn largest_header_words_load_safely() {
    for kind in 0..4 {
        let file = saved(kind);
        let (head, payload) = split(&file);
        for w in 0..(payload.len() / 8).min(40) {
            let mut p = payload.clone();
            p[8 * w..8 * w + 8].copy_from_slice(&u64::MAX.to_le_bytes());
            if let Ok(mut m) = load(kind, &reseal(&head, &p)) {
                let pts = array![[1.5, 1.5], [6.5, 2.5], [100.0, 100.0]];
                m.update(pts.view(), array![1u8, 0, 1].view()).unwrap();
                assert!(
                    m.grid().iter().all(|p| (0.0..=1.0).contains(p)),
                    "kind {kind} word {w}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    /// Up to three payload words overwritten: an error, or a mapper that
    /// updates and decodes to probabilities in [0, 1].
    #[test]
    fn crafted_payloads_are_rejected_or_safe(
        kind in 0usize..4,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), hostile()), 1..4),
    ) {
        let file = saved(kind);
        let (head, mut payload) = split(&file);
        for (at, value) in &edits {
            let words = payload.len() / 8;
            let i = at.index(words) * 8;
            payload[i..i + 8].copy_from_slice(&value.to_le_bytes());
        }
        let crafted = reseal(&head, &payload);
        if let Ok(mut m) = load(kind, &crafted) {
            let pts = array![[1.5, 1.5], [6.5, 2.5]];
            m.update(pts.view(), array![1u8, 0].view()).unwrap();
            let g = m.grid();
            prop_assert!(
                g.iter().all(|p| (0.0..=1.0).contains(p)),
                "a loaded mapper decodes to values outside [0, 1]"
            );
        }
    }

    /// Truncated or extended files are refused.
    #[test]
    fn truncated_or_extended_files_are_rejected(
        kind in 0usize..4,
        cut in any::<prop::sample::Index>(),
        extra in proptest::collection::vec(any::<u8>(), 1..16),
    ) {
        let file = saved(kind);
        let n = cut.index(file.len());
        prop_assert!(load(kind, &file[..n]).is_err());
        let mut longer = file.clone();
        longer.extend_from_slice(&extra);
        prop_assert!(load(kind, &longer).is_err());
    }

    /// Arbitrary bytes after a valid magic never panic a loader.
    #[test]
    fn arbitrary_bytes_are_rejected(
        kind in 0usize..4,
        tail in proptest::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut file = b"SPKMAP\0\x01".to_vec();
        file.extend_from_slice(&tail);
        let _ = load(kind, &file);
    }
}

#[test]
fn a_huge_dimension_in_a_resealed_vsa_state_is_an_error() {
    // The first payload fields: a length-prefixed bounds list (8 + 32
    // bytes), the resolution (8), then `dim`.
    let file = saved(0);
    let (head, mut payload) = split(&file);
    payload[48..56].copy_from_slice(&u64::MAX.to_le_bytes());
    let e = load(0, &reseal(&head, &payload)).err().expect("rejected");
    assert!(matches!(e, Error::StateFormat(m) if m.contains("dim")));
}

#[test]
fn non_finite_vsa_memories_and_bad_flags_are_rejected_at_load() {
    // Payload: bounds (8 + 32 bytes), resolution, dim, length scale,
    // tiles, two radii, seed, dropped (8 each), the filled flags (8-byte
    // length, then one byte per group), then the memory, an f64 array
    // last.
    let file = saved(0);
    let (head, payload) = split(&file);
    let n = payload.len();
    for (at, bytes) in [
        (n - 8, f64::NAN.to_le_bytes().to_vec()),
        (n - 8, f64::INFINITY.to_le_bytes().to_vec()),
        (112, vec![2u8]),
    ] {
        let mut p = payload.clone();
        p[at..at + bytes.len()].copy_from_slice(&bytes);
        let e = load(0, &reseal(&head, &p)).err().expect("rejected");
        assert!(
            matches!(&e, Error::StateFormat(m) if m.contains("invalid values")),
            "{at}: {e:?}"
        );
    }
    assert!(load(0, &reseal(&head, &payload)).is_ok());
}

#[test]
fn a_denormal_bhm_variance_is_rejected_at_load() {
    let file = saved(1);
    let (head, mut payload) = split(&file);
    // The variances are the last array of the payload.
    let n = payload.len();
    payload[n - 8..].copy_from_slice(&5e-324f64.to_le_bytes());
    let e = load(1, &reseal(&head, &payload)).err().expect("rejected");
    assert!(
        matches!(&e, Error::StateFormat(m) if m.contains("variances")),
        "{e:?}"
    );
}

/// A loader checks the arrays against the sizes the stored parameters
/// imply before those parameters size anything: a few header bytes must
/// not make it allocate a large map. `(payload offset, value)` edits.
fn refused_within_the_file_size(kind: usize, edits: &[(usize, u64)], what: &str) {
    let file = saved(kind);
    let (head, mut payload) = split(&file);
    for &(at, value) in edits {
        payload[at..at + 8].copy_from_slice(&value.to_le_bytes());
    }
    let crafted = reseal(&head, &payload);
    let (result, peak) = peak_bytes(|| load(kind, &crafted).map(|_| ()));
    let e = result.expect_err("rejected");
    assert!(
        matches!(&e, Error::StateFormat(m) if m.contains(what)),
        "{e:?}"
    );
    assert!(
        peak < 16 * crafted.len() + (1 << 20),
        "loading a {} byte file allocated {peak} bytes",
        crafted.len()
    );
}

#[test]
fn a_crafted_vsa_dimension_is_refused_before_it_sizes_the_map() {
    // dim (payload bytes 48..56) 2^20: within the cap, 128 MB of tables.
    refused_within_the_file_size(0, &[(48, 1 << 20)], "memory length mismatch");
}

#[test]
fn a_crafted_bhm_hinge_spacing_is_refused_before_it_sizes_the_map() {
    // Four bounds and the resolution (40 bytes), gamma, then the hinge
    // spacing: 4 mm gives 2000 x 2000 hinges, 64 MB of prior.
    refused_within_the_file_size(1, &[(48, 0.004f64.to_bits())], "mean length");
}

#[test]
fn a_bhm_variance_array_one_short_is_refused() {
    let file = saved(1);
    let (head, payload) = split(&file);
    // The variances are the last array: a length, then that many values.
    let n = payload.len();
    let word = |i: usize| u64::from_le_bytes(payload[i..i + 8].try_into().unwrap());
    let at = (0..n - 8)
        .step_by(8)
        .find(|&i| word(i).checked_mul(8) == Some((n - i - 8) as u64))
        .expect("the variance length prefix");
    let count = word(at);
    let mut shorter = payload[..n - 8].to_vec();
    shorter[at..at + 8].copy_from_slice(&(count - 1).to_le_bytes());
    let e = load(1, &reseal(&head, &shorter)).err().expect("rejected");
    assert!(
        matches!(&e, Error::StateFormat(m) if m.contains("variance length")),
        "{e:?}"
    );
}

#[test]
fn payload_bytes_no_field_reads_are_refused() {
    // A word appended inside the checksummed payload of every kind.
    for kind in 0..4 {
        let file = saved(kind);
        let (head, mut payload) = split(&file);
        payload.extend_from_slice(&[0u8; 8]);
        let e = load(kind, &reseal(&head, &payload))
            .err()
            .expect("rejected");
        assert!(
            matches!(&e, Error::StateFormat(m) if m.contains("trailing bytes")),
            "kind {kind}: {e:?}"
        );
    }
}
