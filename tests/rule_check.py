"""Checks that every input-safety rule has a test that fails without it.

Each entry of `RULES` names a rule of the input contract (README, "Errors
and limits"), a minimal edit that removes it (an exact text replacement in
one file) and the tests meant to cover it. For each rule the script applies
the edit, rebuilds what the tests need (the debug extension through
`maturin develop` for Python tests of Rust code), runs the tests and
restores the file with `git checkout -- FILE`. A rule is covered when at
least one of its tests fails with the edit applied; an edit that no longer
applies (the text moved) or does not compile is reported as such.

Tests run under `ulimit -v` (so that a rule whose removal lets an input
allocate gigabytes fails fast instead of swapping the machine) and a
timeout (a removed interrupt or FIFO check hangs).

    .venv/bin/python tests/rule_check.py              # every rule
    .venv/bin/python tests/rule_check.py --baseline   # the tests pass unedited
    .venv/bin/python tests/rule_check.py grid. persist.  # rules by name prefix

Run it in a clean work tree (it refuses otherwise); afterwards the debug
extension is installed: `make ext` puts the release build back.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = ROOT / ".venv" / "bin" / "python"
MEMORY_LIMIT_KIB = 6_000_000
TIMEOUT_S = 300


@dataclass(frozen=True)
class Rule:
    name: str
    file: str
    old: str
    new: str
    # "cargo ARGS" (passed to `cargo test`) or "py NODEID ..." (pytest).
    tests: tuple[str, ...]
    # Seconds per test run; rules whose removal makes a test hang get less.
    timeout_s: int = TIMEOUT_S
    # Further (file, old, new) edits, for a rule checked in two places.
    also: tuple[tuple[str, str, str], ...] = ()

    def edits(self) -> list[tuple[str, str, str]]:
        return [(self.file, self.old, self.new), *self.also]


INPUT_SAFETY = "tests/python/test_input_safety.py"
SNN_LIMITS = "tests/python/test_snn_limits.py"

RULES: list[Rule] = [
    # --- geometry::grid -----------------------------------------------------
    Rule(
        "grid.axis_below_one_cell_counts_one",
        "src/geometry/grid.rs",
        "Some((cells as usize).max(1))",
        "Some(cells as usize)",
        ("cargo -p spikemap --lib geometry::grid",
         f"py {INPUT_SAFETY}::test_a_huge_resolution_gives_a_one_cell_grid"),
    ),
    Rule(
        "grid.cell_cap_on_the_product",
        "src/geometry/grid.rs",
        "if nx.checked_mul(ny).is_none_or(|n| n > MAX_CELLS) {",
        "if nx.checked_mul(ny).is_none() {",
        ("cargo -p spikemap --lib geometry::grid",),
    ),
    Rule(
        "grid.cell_cap_per_axis_before_the_cast",
        "src/geometry/grid.rs",
        "if n.is_nan() || n > MAX_CELLS as f64 {",
        "if n.is_nan() {",
        ("cargo -p spikemap --lib geometry::grid",),
    ),
    Rule(
        "grid.float_spacing",
        "src/geometry/grid.rs",
        "if resolution_m < MIN_FLOAT_STEPS_PER_CELL * step {",
        "if false {",
        ("cargo -p spikemap --lib geometry::grid",
         f"py {INPUT_SAFETY}::test_a_resolution_below_the_float_spacing_is_rejected"),
    ),
    Rule(
        "grid.finite_extent",
        "src/geometry/grid.rs",
        "if !(extent_x.is_finite() && extent_y.is_finite()) {",
        "if false {",
        ("cargo -p spikemap --lib geometry::grid::tests::an_extent_beyond_the_f64_range_is_named",),
    ),
    # --- geometry::scan -----------------------------------------------------
    Rule(
        "scan.total_point_cap",
        "src/geometry/scan.rs",
        "if total.is_none_or(|t| t > MAX_SCAN_POINTS) {",
        "if total.is_none() {",
        ("cargo -p spikemap --lib geometry::scan",
         f"py {INPUT_SAFETY}::test_scan_to_points_caps_the_total_point_count"),
    ),
    Rule(
        "scan.per_ray_cap",
        "src/geometry/scan.rs",
        "if interpolation > MAX_INTERPOLATION {",
        "if false {",
        ("cargo -p spikemap --lib geometry::scan::tests::the_points_per_ray_are_capped",),
    ),
    Rule(
        "scan.ray_count_cap",
        "src/geometry/scan.rs",
        "if (1..=MAX_RAYS).contains(&n_rays) {",
        "if (1..).contains(&n_rays) {",
        ("cargo -p spikemap --lib geometry::scan",
         f"py {INPUT_SAFETY}::test_lidar_beam_counts_are_capped {INPUT_SAFETY}::test_angle_helpers_cap_the_ray_count"),
    ),
    Rule(
        "scan.ray_count_nonzero",
        "src/geometry/scan.rs",
        "if (1..=MAX_RAYS).contains(&n_rays) {",
        "if (0..=MAX_RAYS).contains(&n_rays) {",
        ("cargo -p spikemap --lib geometry::scan",
         f"py {INPUT_SAFETY}::test_lidar_beam_counts_are_capped {INPUT_SAFETY}::test_angle_helpers_cap_the_ray_count"),
    ),
    # --- envs::racecar::mapfile -----------------------------------------------
    Rule(
        "mapfile.pixel_cap",
        "src/envs/racecar/mapfile.rs",
        "Some(n) if n > 0 && n <= MAX_MAP_PIXELS => Ok(n),",
        "Some(n) if n > 0 => Ok(n),",
        ("cargo -p spikemap --lib envs::racecar::mapfile",
         f"py {INPUT_SAFETY}::test_a_tiny_png_declaring_a_huge_image_is_refused"),
    ),
    Rule(
        "mapfile.pixel_count_checked_mul",
        "src/envs/racecar/mapfile.rs",
        "match width.checked_mul(height) {",
        "match Some(width.wrapping_mul(height)) {",
        ("cargo -p spikemap --lib envs::racecar::mapfile::tests::a_pgm_size_that_wraps_to_a_few_pixels_is_refused",),
    ),
    Rule(
        "mapfile.png_raw_bytes_vs_file_length",
        "src/envs/racecar/mapfile.rs",
        "if raw > holds {",
        "if false {",
        ("cargo -p spikemap --test map_images a_png_its_file_cannot_hold",),
    ),
    Rule(
        "mapfile.png_decoder_limits",
        "src/envs/racecar/mapfile.rs",
        "bytes: MAX_MAP_PIXELS * 4,",
        "bytes: usize::MAX,",
        ("cargo -p spikemap --test map_images an_inflate_bomb",),
    ),
    Rule(
        "mapfile.pgm_pixels_vs_file_length",
        "src/envs/racecar/mapfile.rs",
        "if available < needed {",
        "if false {",
        ("cargo -p spikemap --lib envs::racecar::mapfile",),
    ),
    Rule(
        "mapfile.image_inside_map_folder",
        "src/envs/racecar/mapfile.rs",
        "if !img.starts_with(&dir) {",
        "if false {",
        (f"py {INPUT_SAFETY}::test_map_images_must_stay_in_the_map_folder",),
    ),
    Rule(
        "mapfile.yaml_resolution_positive",
        "src/envs/racecar/mapfile.rs",
        'crate::error::require_positive("resolution", resolution_m)?;',
        "",
        ("cargo -p spikemap --lib envs::racecar::mapfile",),
    ),
    Rule(
        "mapfile.yaml_origin_finite",
        "src/envs/racecar/mapfile.rs",
        "if origin.iter().any(|v| !v.is_finite()) {",
        "if false {",
        ("cargo -p spikemap --lib envs::racecar::mapfile",),
    ),
    Rule(
        "mapfile.yaml_thresholds_ordered",
        "src/envs/racecar/mapfile.rs",
        "if !(0.0..=1.0).contains(&free) || !(0.0..=1.0).contains(&occ) || free > occ {",
        "if false {",
        ("cargo -p spikemap --lib envs::racecar::mapfile",),
    ),
    # --- persist --------------------------------------------------------------
    Rule(
        "persist.regular_files_only",
        "src/persist.rs",
        "if !std::fs::metadata(path).map_err(named)?.is_file() {\n        return Err(not_regular());\n    }\n",
        "",
        (f"py {INPUT_SAFETY}::test_fifos_are_refused_not_read",),
        timeout_s=90,
    ),
    Rule(
        "persist.file_size_cap",
        "src/persist.rs",
        "if bytes.len() as u64 > max_bytes {",
        "if false {",
        ("cargo -p spikemap --lib persist::tests::files_longer_than_their_cap_are_refused",),
    ),
    Rule(
        "persist.magic_first",
        "src/persist.rs",
        "if magic != MAGIC {\n            return Err(Error::StateFormat(",
        "if false {\n            return Err(Error::StateFormat(",
        ("cargo -p spikemap --lib persist",
         f"py {INPUT_SAFETY}::test_a_large_file_is_refused_by_its_magic_without_being_read"),
    ),
    Rule(
        "persist.payload_length_cap",
        "src/persist.rs",
        "if len > MAX_PAYLOAD_BYTES {",
        "if false {",
        ("cargo -p spikemap --lib persist",),
    ),
    Rule(
        "persist.payload_read_in_pieces",
        "src/persist.rs",
        "let buf = read_payload(r, len)?;",
        'let buf = read_exact(r, len as usize, "payload")?;',
        ("cargo -p spikemap --lib persist",
         f"py {INPUT_SAFETY}::test_a_declared_payload_beyond_the_file_is_an_error"),
    ),
    Rule(
        "persist.checksum",
        "src/persist.rs",
        "if sum != fnv1a64(&buf) {",
        "if false {",
        ("cargo -p spikemap --lib persist",),
    ),
    Rule(
        "persist.nothing_after_the_checksum",
        "src/persist.rs",
        "Ok(_) => {\n                    return Err(Error::StateFormat(\n"
        "                        \"unexpected bytes after the checksum\".into(),\n"
        "                    ))\n                }",
        "Ok(_) => break,",
        ("cargo -p spikemap --lib persist",
         f"py {INPUT_SAFETY}::test_bytes_after_the_checksum_are_rejected"),
    ),
    Rule(
        "persist.array_length_checked_mul",
        "src/persist.rs",
        "if n.checked_mul(elem as u64).is_none_or(|b| b > remaining) {",
        "if n.wrapping_mul(elem as u64) > remaining {",
        ("cargo -p spikemap --lib persist::tests::array_lengths", "cargo -p spikemap --test state_files"),
    ),
    Rule(
        "persist.array_length_vs_payload",
        "src/persist.rs",
        "if n.checked_mul(elem as u64).is_none_or(|b| b > remaining) {",
        "if n.checked_mul(elem as u64).is_none() {",
        ("cargo -p spikemap --lib persist::tests::array_lengths", "cargo -p spikemap --test state_files"),
    ),
    Rule(
        "persist.payload_fully_consumed",
        "src/persist.rs",
        "if self.pos == self.buf.len() {",
        "if true {",
        ("cargo -p spikemap --test state_files payload_bytes_no_field_reads",),
    ),
    # --- mapper loaders -------------------------------------------------------
    Rule(
        "vsa_load.memory_length_checked_mul",
        "src/mapper/vsa_ogm.rs",
        "let implied = config\n            .tiles\n            .checked_mul(config.tiles)\n",
        "let implied = Some(config.tiles * config.tiles)\n",
        ("cargo -p spikemap --test state_files",),
    ),
    Rule(
        "vsa_load.memory_length_before_new",
        "src/mapper/vsa_ogm.rs",
        "if config.dim > MAX_DIM || implied != Some(memory.len()) {",
        "if false {",
        ("cargo -p spikemap --test state_files a_crafted_vsa_dimension",),
    ),
    Rule(
        "vsa_load.memory_values_finite",
        "src/mapper/vsa_ogm.rs",
        "if memory.iter().any(|v| !v.is_finite()) || filled.iter().any(|&f| f > 1) {",
        "if false {",
        ("cargo -p spikemap --test state_files",),
    ),
    Rule(
        "bhm_load.diag_variance_range",
        "src/mapper/bhm.rs",
        "if !var.iter().all(|&v| variance_in_range(v)) {",
        "if false {",
        ("cargo -p spikemap --test state_files",
         f"py {INPUT_SAFETY}::test_a_denormal_bhm_variance_is_rejected_at_load"),
    ),
    Rule(
        "bhm_load.full_marginal_variance_range",
        "src/mapper/bhm.rs",
        "                .all(variance_in_range)\n            {",
        "                .all(|_| true)\n            {",
        ("cargo -p spikemap --test state_files",),
    ),
    Rule(
        "bhm_load.precision_entries_and_symmetry",
        "src/mapper/bhm.rs",
        "if !prec.iter().all(|v| v.abs() <= 1.0 / MIN_VARIANCE) || m != m.transpose() {",
        "if false {",
        ("cargo -p spikemap --test state_files",),
    ),
    Rule(
        "bhm_load.mean_range",
        "src/mapper/bhm.rs",
        "if mean.iter().any(|v| v.is_nan() || v.abs() > MAX_ABS_MEAN) {",
        "if false {",
        ("cargo -p spikemap --test state_files",),
    ),
    Rule(
        "bhm_load.array_lengths_before_new",
        "src/mapper/bhm.rs",
        'expect_eq("variance length", second.len(), d)?;',
        "",
        ("cargo -p spikemap --test state_files a_bhm_variance_array_one_short",),
    ),
    Rule(
        "bhm_load.mean_length_before_new",
        "src/mapper/bhm.rs",
        'expect_eq("mean length", mean.len(), d)?;',
        "",
        ("cargo -p spikemap --test state_files a_crafted_bhm_hinge_spacing",),
    ),
    # --- mapper constructors --------------------------------------------------
    Rule(
        "bhm.prior_variance_range",
        "src/mapper/bhm.rs",
        "if !variance_in_range(config.prior_variance) {",
        "if false {",
        ("cargo -p spikemap --test bhm",
         f"py {INPUT_SAFETY}::test_prior_variances_that_updates_cannot_survive_are_rejected"),
    ),
    Rule(
        "bhm.hinge_cap",
        "src/mapper/bhm.rs",
        "if hx * hy > MAX_HINGES_DIAG as f64 {",
        "if false {",
        ("cargo -p spikemap --test bhm", "cargo -p spikemap --test state_files"),
    ),
    Rule(
        "bhm.hinge_axis_below_one_counts_one",
        "src/mapper/bhm.rs",
        "let hy = hinges_for(y_max - y_min, spacing).max(1.0);",
        "let hy = hinges_for(y_max - y_min, spacing);",
        ("cargo -p spikemap --test bhm a_spacing_beyond_the_world",),
    ),
    Rule(
        "bhm.full_covariance_hinge_cap",
        "src/mapper/bhm.rs",
        "if config.full_covariance && m > MAX_HINGES_FULL {",
        "if false {",
        ("cargo -p spikemap --test bhm",),
    ),
    Rule(
        "bhm.kernel_support_cap",
        "src/mapper/bhm.rs",
        "if features.max_span > MAX_SUPPORT_PER_AXIS {",
        "if false {",
        ("cargo -p spikemap --test bhm",),
    ),
    Rule(
        "bhm.iteration_cap",
        "src/mapper/bhm.rs",
        "if !(1..=MAX_ITERATIONS).contains(&config.iterations) {",
        "if config.iterations == 0 {",
        ("cargo -p spikemap --test bhm",),
    ),
    Rule(
        "vsa.dim_cap",
        "src/mapper/vsa_plan.rs",
        "if !(2..=MAX_DIM).contains(&config.dim) {",
        "if config.dim < 2 {",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "vsa.state_bytes_cap",
        "src/mapper/vsa_plan.rs",
        "if state_bytes.is_none_or(|b| b > MAX_STATE_BYTES) {",
        "if state_bytes.is_none() {",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "spiking.neuron_cap",
        "src/mapper/spiking/mod.rs",
        ".is_none_or(|n| n > MAX_NEURONS as u128)",
        ".is_none_or(|n| n > u128::MAX)",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "spiking.steps_per_cycle_cap",
        "src/mapper/spiking/config.rs",
        "if !(4..=MAX_STEPS_PER_CYCLE).contains(&p) {",
        "if p < 4 {",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "spiking.readout_cycles_cap",
        "src/mapper/spiking/config.rs",
        "if self.readout_cycles == 0 || self.readout_cycles > MAX_READOUT_CYCLES {",
        "if self.readout_cycles == 0 {",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "spiking.points_per_cycle_cap",
        "src/mapper/spiking/config.rs",
        "if self.points_per_cycle == 0 || self.points_per_cycle > MAX_POINTS_PER_CYCLE {",
        "if self.points_per_cycle == 0 {",
        (f"py {INPUT_SAFETY}::test_mapper_sizes_are_capped_before_allocation",),
    ),
    Rule(
        "spiking.jitter_check_saturates",
        "src/mapper/spiking/config.rs",
        "if self.jitter_steps().saturating_mul(2) >= p {",
        "if 2 * self.jitter_steps() >= p {",
        ("cargo -p spikemap --test spiking_mapper bad_parameters_and_input_are_typed_errors",),
    ),
    Rule(
        "spiking.delay_hops_cap",
        "src/mapper/spiking/config.rs",
        "if self.delay_hops() > MAX_DELAY_HOPS {",
        "if false {",
        ("cargo -p spikemap --test spiking_mapper capped_delays_run_through_relays_and_change_no_map",),
    ),
    Rule(
        "spiking.jitter_within_a_relay_hop",
        "src/mapper/spiking/config.rs",
        "if self.delay_hops() > 1 && self.jitter_steps() >= self.max_delay_steps {",
        "if false {",
        ("cargo -p spikemap --test spiking_mapper capped_delays_run_through_relays_and_change_no_map",),
    ),
    # --- snn ------------------------------------------------------------------
    Rule(
        "snn.dt_range",
        "src/snn/network.rs",
        "if !(MIN_DT_MS..=MAX_DT_MS).contains(&dt_ms) {",
        "if false {",
        (f"py {SNN_LIMITS}::test_time_step_and_pool_size_are_capped",),
    ),
    Rule(
        "snn.thread_cap",
        "src/snn/network.rs",
        "if threads == 0 || threads > MAX_THREADS {",
        "if threads == 0 {",
        (f"py {SNN_LIMITS}::test_time_step_and_pool_size_are_capped",),
    ),
    Rule(
        "snn.population_cap",
        "src/snn/network.rs",
        "if n > MAX_POPULATION {",
        "if false {",
        (f"py {SNN_LIMITS}::test_population_size_is_capped_before_allocation",),
    ),
    Rule(
        "snn.run_length_cap",
        "src/snn/network.rs",
        "if steps > MAX_RUN_STEPS as f64 {",
        "if false {",
        (f"py {SNN_LIMITS}::test_run_length_is_capped",),
        timeout_s=60,
    ),
    # --- bindings (python/src) --------------------------------------------------
    Rule(
        "bindings.runs_check_for_interrupts",
        "python/src/snn.rs",
        "        py.check_signals()?;\n",
        "",
        (f"py {SNN_LIMITS}::test_a_long_run_stops_on_ctrl_c_within_a_second",),
        timeout_s=60,
    ),
    Rule(
        "bindings.spike_counts_sized_by_population",
        "python/src/snn.rs",
        "Ok(r.counts(n, from_step, to_step).into_pyarray(py))",
        "let n = r.ids.iter().map(|&i| i as usize + 1).max().unwrap_or(0).min(n);\n"
        "        Ok(r.counts(n, from_step, to_step).into_pyarray(py))",
        (f"py {SNN_LIMITS}::test_spike_counts_cover_the_whole_population",),
    ),
    Rule(
        "bindings.projection_weight_shape",
        "python/src/snn.rs",
        "if a.ndim() == 0 || a.shape() == shape {",
        "if a.ndim() == 0 || a.len() == shape.iter().product::<usize>() {",
        (f"py {SNN_LIMITS}::test_dense_weights_must_have_the_projection_shape",),
    ),
    Rule(
        "bindings.panic_is_internal_error",
        "python/src/guard.rs",
        "match catch_unwind(AssertUnwindSafe(body)) {",
        "match Ok::<_, Box<dyn std::any::Any + Send>>(body()) {",
        (f"py {INPUT_SAFETY}::test_a_rust_panic_is_an_internal_error_not_a_base_exception",),
    ),
    Rule(
        "bindings.overflow_is_invalid_parameter",
        "python/src/guard.rs",
        "if e.is_instance_of::<PyOverflowError>(obj.py()) {",
        "if false {",
        (f"py {INPUT_SAFETY}::test_out_of_range_integers_are_invalid_parameters_not_overflow_errors",),
    ),
    Rule(
        "bindings.every_function_guarded",
        "python/src/geometry.rs",
        "#[guarded]\n#[pyfunction]\npub fn full_circle_angles",
        "#[pyfunction]\npub fn full_circle_angles",
        (f"py {INPUT_SAFETY}::test_every_binding_function_is_guarded",),
    ),
    Rule(
        "bindings.state_files_streamed",
        "python/src/mappers.rs",
        "let mut reader = std::io::BufReader::new(file);",
        "let _ = file;\n                let whole = std::fs::read(&path)?;\n"
        "                let mut reader = &whole[..];",
        (f"py {INPUT_SAFETY}::test_a_large_file_is_refused_by_its_magic_without_being_read",),
    ),
    # --- Python package ---------------------------------------------------------
    Rule(
        "mars.integer_actions_only",
        "python/spikemap/envs/mars.py",
        "if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):",
        "if isinstance(value, str) or value is None:",
        ("py tests/python/test_mars_env.py::test_steps_take_only_integer_actions_and_never_round",),
    ),
    # Checked twice, in Python (for the message) and in the core: disabled
    # together.
    Rule(
        "mars.action_range",
        "python/spikemap/envs/mars.py",
        "if not 0 <= int(value) <= 3:",
        "if False:",
        ("py tests/python/test_mars_env.py::test_steps_take_only_integer_actions_and_never_round",),
        also=(("src/envs/mars.rs",
               "            _ => Err(Error::param(\n                \"action\",",
               "            _ => Ok(Action::MinusY),\n            #[allow(unreachable_patterns)]\n"
               "            _ => Err(Error::param(\n                \"action\","),),
    ),
    Rule(
        "mars.layout_shape",
        "python/spikemap/envs/mars.py",
        "if arr.shape != (size, size):",
        "if arr.ndim != 2:",
        ("py tests/python/test_mars_env.py::test_layouts_must_be_square_zero_one_arrays",),
        also=(("python/src/envs.rs", "if view.dim() != (n, n) {", "if false {"),),
    ),
    Rule(
        "wrappers.latency_info_opt_in",
        "python/spikemap/wrappers.py",
        'self.record_latency = flag(record_latency, "record_latency")',
        "self.record_latency = True",
        ("py tests/python/test_wrappers.py::test_wrapped_env_passes_the_gymnasium_checker",),
    ),
    Rule(
        "wrappers.records_constructor_args",
        "python/spikemap/wrappers.py",
        "        gym.utils.RecordConstructorArgs.__init__(\n"
        "            self, mapper=mapper, obs_shape=obs_shape, record_latency=record_latency, **mapper_kwargs\n"
        "        )\n",
        "",
        ("py tests/python/test_wrappers.py::test_spec_round_trip_keeps_the_mapper_and_its_settings",),
    ),
    Rule(
        "cli.fidelity_out_must_be_a_folder",
        "python/spikemap/fidelity.py",
        "if not part.is_dir():",
        "if False:",
        (f"py {INPUT_SAFETY}::test_fidelity_out_on_an_existing_file_is_an_argument_error",),
    ),
    Rule(
        "cli.fidelity_poses_positive",
        "python/spikemap/fidelity.py",
        "if poses is not None and poses < 1:",
        "if False:",
        ("py tests/python/test_spiking_fidelity.py::test_main_parses_arguments",),
    ),
    # --- simulator: graphs, names, array helpers ------------------------------
    Rule(
        "snn.random_synapse_cap",
        "src/snn/projection.rs",
        "if expected > MAX_RANDOM_SYNAPSES as f64 {",
        "if false {",
        ("cargo -p spikemap --test snn_engine random_connectivity_edge_probabilities_and_ranges",
         "py tests/python/test_snn.py::test_bad_input_raises_typed_errors"),
    ),
    Rule(
        "snn.population_names_unique",
        "src/snn/network.rs",
        "if let Some(k) = self.pops.iter().position(|p| p.name() == name) {",
        "if let Some(k) = None::<usize> {",
        ("cargo -p spikemap --test snn_engine bad_parameters_give_typed_errors",
         "py tests/python/test_snn.py::test_bad_input_raises_typed_errors"),
    ),
    Rule(
        "snn.population_names_nonempty",
        "src/snn/network.rs",
        "if name.is_empty() {",
        "if false {",
        ("cargo -p spikemap --test snn_engine bad_parameters_give_typed_errors",),
    ),
    Rule(
        "nir.node_names_unique",
        "python/spikemap/nir.py",
        "        if name in self:\n",
        "        if False:\n",
        ("py tests/python/test_nir.py::test_a_population_named_like_an_export_node_is_refused",),
    ),
    Rule(
        "protocol.typed_values",
        "python/spikemap/_typed.py",
        "    if isinstance(value, bool) or not isinstance(value, numbers.Integral):\n",
        "    if False:\n",
        ("py tests/python/test_experiments.py::test_protocol_values_of_the_wrong_type_are_refused_not_coerced",),
        also=(("python/spikemap/_typed.py", "    if not isinstance(value, (bool, np.bool_)):\n", "    if False:\n"),),
    ),
    Rule(
        "rl.config_typed_values",
        "python/spikemap/rl.py",
        "        self._check_types()\n",
        "",
        ("py tests/python/test_rl.py::test_config_values_of_the_wrong_type_are_refused_not_converted",),
    ),
    Rule(
        "mars.block_work_bounded",
        "src/envs/mars.rs",
        "        if self.n_blocks > self.size * self.size || painted > MAX_BLOCK_CELLS as u128 {\n",
        "        if false && painted > 0 {\n",
        ("cargo -p spikemap --lib envs::mars::tests::invalid_configs_are_rejected",
         "py tests/python/test_mars_env.py::test_layouts_a_reset_could_not_paint_in_time_are_refused"),
        timeout_s=120,
    ),
    Rule(
        "mars.typed_arguments",
        "python/spikemap/envs/mars.py",
        '            level=None if level is None else integer(level, "level"),\n',
        "            level=None if level is None else int(level),\n",
        ("py tests/python/test_mars_env.py::test_arguments_of_the_wrong_type_are_refused_never_truncated",),
    ),
    Rule(
        "snn.ring_bytes_capped",
        "src/snn/network.rs",
        "    if *total > MAX_RING_BYTES {\n",
        "    if false {\n",
        ("py tests/python/test_snn_limits.py::test_delay_rings_beyond_the_cap_are_refused_not_an_abort",),
    ),
    Rule(
        "snn.recorded_spikes_capped",
        "src/snn/network.rs",
        "            if held + spikes.len() > self.max_recorded_spikes {\n",
        "            if false {\n",
        ("cargo -p spikemap --test snn_engine full_spike_recorders_count_what_they_drop",
         "py tests/python/test_snn_limits.py::test_a_run_that_fills_the_spike_recorders_stops_and_says_so"),
    ),
    Rule(
        "bindings.state_values_capped",
        "python/src/snn.rs",
        "    if values > spikemap::snn::MAX_RECORDED_STATE_VALUES as u128 {\n",
        "    if values > u128::MAX {\n",
        ("py tests/python/test_snn_limits.py::test_a_run_whose_state_samples_would_not_fit_is_refused_before_it_starts",),
    ),
    Rule(
        "nir.fields_finite",
        "python/spikemap/nir.py",
        "    if bad:\n        raise NirConversionError(f\"node `{node_name}`: `{field_name}` has {bad}",
        "    if False:\n        raise NirConversionError(f\"node `{node_name}`: `{field_name}` has {bad}",
        ("py tests/python/test_nir.py::test_non_finite_zero_or_non_numeric_neuron_fields_are_refused_by_node_and_field",
         "py tests/python/test_nir.py::test_non_finite_delays_are_refused_by_node"),
    ),
    Rule(
        "nir.no_loop_without_a_neuron",
        "python/spikemap/nir.py",
        "        if at in path[1:]:\n",
        "        if False:\n",
        ("py tests/python/test_nir.py::test_a_cycle_of_delay_nodes_is_refused_not_followed_forever",),
        timeout_s=60,
    ),
    Rule(
        "nir.paths_bounded",
        "python/spikemap/nir.py",
        "        if walked[0] > max_walked:\n",
        "        if False:\n",
        ("py tests/python/test_nir.py::test_delay_nodes_that_fork_and_merge_are_refused_before_their_paths_explode",),
        timeout_s=60,
    ),
    Rule(
        "snn.spike_counts_ids_in_range",
        "python/spikemap/snn.py",
        "if len(ids) and (ids.min() < 0 or ids.max() >= n):",
        "if False:",
        ("py tests/python/test_snn.py::test_spike_array_helpers_refuse_what_they_would_get_wrong",),
    ),
    # --- bindings, tools -------------------------------------------------------
    Rule(
        "bindings.racecar_run_checks_for_interrupts",
        "python/src/racecar.rs",
        "            py.check_signals()?;\n",
        "",
        ("py tests/python/test_racecar.py::test_a_long_simulator_run_stops_on_ctrl_c_within_a_second",),
    ),
    Rule(
        "bindings.scene_cast_finite",
        "python/src/scene.rs",
        '        spikemap::error::require_finite("x, y, angle", &[x, y, angle]).map_err(to_py)?;\n',
        "",
        ("py tests/python/test_geometry.py::test_scene_cast_refuses_what_has_no_range",),
    ),
    Rule(
        "bindings.metrics_finite",
        "python/src/scene.rs",
        'let s = convert::finite_vector(scores, "scores")?;',
        'let s = convert::vector(scores, "scores", None)?;',
        ("py tests/python/test_metrics.py::test_non_finite_scores_and_values_are_refused",),
    ),
    Rule(
        "rl.sb3_batch_asserts",
        "python/spikemap/rl.py",
        'if self.ppo_kwargs.get("normalize_advantage", True):',
        "if False:",
        ("py tests/python/test_rl.py::test_bad_configs_are_rejected",),
    ),
    Rule(
        "wrappers.obs_shape_cap",
        "python/spikemap/wrappers.py",
        "if nx * ny > MAX_GRID_CELLS:",
        "if False:",
        ("py tests/python/test_wrappers.py::test_envs_without_the_lidar_interface_or_bad_mappers_are_rejected",),
    ),
    Rule(
        "experiments.damaged_run_files_named",
        "python/spikemap/runfiles.py",
        "    except (json.JSONDecodeError, UnicodeDecodeError) as exc:\n",
        "    except ZeroDivisionError as exc:\n",
        ("py tests/python/test_experiments.py::test_a_damaged_result_file_is_named_and_nothing_is_rewritten",),
    ),
    Rule(
        "evaluation.damaged_model_named",
        "python/spikemap/evaluation.py",
        "    except (ValueError, KeyError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError,\n",
        "    except (ZeroDivisionError,\n",
        ("py tests/python/test_evaluation.py::test_a_damaged_run_folder_is_named_not_a_traceback",),
    ),
    Rule(
        "protocol.distinct_run_folders",
        "python/spikemap/experiments/protocol.py",
        "        if len(set(paths)) != len(paths):\n",
        "        if False:\n",
        ("py tests/python/test_experiments.py::test_a_protocol_whose_runs_share_a_folder_makes_no_sweep_folder",),
    ),
    Rule(
        "cli.train_checks_before_locking",
        "python/spikemap/cli.py",
        "    config.validate()\n    check_checkpoint_every(args.checkpoint_every)\n",
        "",
        ("py tests/python/test_checkpoints.py::test_bad_checkpoint_intervals_are_refused_before_anything_is_written",),
    ),
    Rule(
        "cli.train_refuses_a_held_checkpoint_folder",
        "python/spikemap/experiments/runner.py",
        "            if not wait:\n",
        "            if False:\n",
        ("py tests/python/test_checkpoints.py::test_cli_train_refuses_a_checkpoint_folder_another_process_holds",),
        timeout_s=120,
    ),
    Rule(
        "snn.jitter_saturates",
        "src/snn/network.rs",
        "        let longest = (proj.delays.max() as u64)\n"
        "            .saturating_add(self.noise[pre.0].max_shift_steps(self.dt_ms));\n",
        "        let longest = proj.delays.max() as u64 + self.noise[pre.0].max_shift_steps(self.dt_ms);\n",
        ("cargo -p spikemap --test snn_engine a_huge_jitter",),
        also=(("src/snn/network.rs", "            .unwrap_or(0)\n            .saturating_add(noise.max_shift_steps(self.dt_ms));",
               "            .unwrap_or(0)\n            + noise.max_shift_steps(self.dt_ms);"),),
    ),
    Rule(
        "snn.payload_bits",
        "src/snn/network.rs",
        "        if noise.payload_bits > MAX_SIGNIFICANT_BITS {",
        "        if noise.payload_bits > u8::MAX {",
        ("cargo -p spikemap --test snn_engine a_huge_jitter",),
    ),
    Rule(
        "snn.run_reports_full_recorders",
        "src/snn/network.rs",
        "            0 => Ok(()),",
        "            _ if true => Ok(()),",
        ("cargo -p spikemap --test snn_engine full_spike_recorders",),
    ),
    Rule(
        "vsa.dense_scan_outside",
        "src/mapper/vsa_ogm.rs",
        "        if report.accepted == 0 || report.accepted < NUFFT_MIN_POINTS_PER_SLOT",
        "        if report.accepted < NUFFT_MIN_POINTS_PER_SLOT",
        ("cargo -p spikemap --test vsa_ogm a_dense_scan_wholly",),
    ),
    Rule(
        "racecar.footprint_samples",
        "src/envs/racecar/mod.rs",
        "        if samples > MAX_FOOTPRINT_SAMPLES as u128 {",
        "        if samples > u128::MAX {",
        ("cargo -p spikemap --test racecar_env a_map_much_finer",
         "py tests/python/test_racecar.py::test_a_map_much_finer_than_the_car_is_refused_not_an_abort"),
    ),
    Rule(
        "racecar.restore_bounds",
        "src/envs/racecar/mod.rs",
        ".find(|&(_, x, limit)| x > limit)",
        ".find(|&(_, x, limit)| x > limit * f64::INFINITY)",
        ("cargo -p spikemap --test racecar_env an_unreachable",),
    ),
    Rule(
        "racecar.negate_integer",
        "src/envs/racecar/mapfile.rs",
        "        other => other.parse::<i64>().map(|n| n != 0).map_err(|_| {",
        "        other => number(other, key).map(|n| n != 0.0).map_err(|_: Error| {",
        ("cargo -p spikemap --lib negate_is_an_integer",),
    ),
    Rule(
        "racecar.pgm_maxval",
        "src/envs/racecar/mapfile.rs",
        "        if v > maxval {",
        "        if v > usize::MAX / 256 {",
        ("cargo -p spikemap --lib pgm_binary_and_ascii_agree",),
    ),
    Rule(
        "racecar.typed_arguments",
        "python/spikemap/envs/racecar.py",
        'lidar_parallel=flag(lidar_parallel, "lidar_parallel"),',
        "lidar_parallel=bool(lidar_parallel),",
        ("py tests/python/test_racecar.py::test_wrongly_typed_settings_are_refused_not_converted",),
    ),
    Rule(
        "racecar.reset_checks_first",
        "python/spikemap/envs/racecar.py",
        "        super().reset(seed=seed)  # after the checks: a refused reset changes nothing\n",
        "",
        ("py tests/python/test_racecar.py::test_a_refused_reset_changes_nothing",),
        also=(("python/spikemap/envs/racecar.py",
               "        if options is not None and not isinstance(options, dict):",
               "        super().reset(seed=seed)\n        if options is not None and not isinstance(options, dict):"),),
    ),
    Rule(
        "racecar.pickled_track",
        "python/spikemap/envs/racecar.py",
        "        if fingerprint is not None and sim.track_fingerprint != fingerprint:",
        "        if False:",
        ("py tests/python/test_racecar.py::test_a_pickled_env_finds_its_track_from_another_folder_and_refuses_an_edited_one",),
    ),
    Rule(
        "bindings.lists_like_arrays",
        "python/src/convert.rs",
        "    let obj = if obj.cast::<PyUntypedArray>().is_ok() {",
        "    let obj = if obj.cast::<PyUntypedArray>().is_ok() || obj.is_instance_of::<pyo3::types::PyList>() {",
        ("py tests/python/test_array_input.py::test_non_real_input_is_refused_by_argument_name",),
    ),
    Rule(
        "bindings.fallible_record_copy",
        "python/src/snn.rs",
        "    let mut out = Vec::new();\n    out.try_reserve_exact(values.len()).map_err(|_| {",
        "    let mut out = values.to_vec();\n    out.truncate(0);\n    out.try_reserve_exact(values.len()).map_err(|_| {",
        ("py tests/python/test_snn_limits.py::test_reading_a_record_without_the_memory_for_its_copy_is_a_memory_error_not_an_abort",),
        timeout_s=180,
    ),
    Rule(
        "spiking.neuron_count",
        "src/mapper/spiking/network.rs",
        "        .checked_add(relays)",
        "        .checked_add(relays - relays)",
        ("cargo -p spikemap --lib the_neuron_count",),
    ),
    Rule(
        "spiking.noise_streams_saved",
        "src/mapper/spiking/mod.rs",
        "            m.net.net.set_noise_rng_states(&states).map_err(bad)?;",
        "            let _ = states;",
        ("cargo -p spikemap --test spiking_mapper a_saved_noisy",),
    ),
    Rule(
        "nir.linear_rows",
        "python/spikemap/nir.py",
        "            elif w.shape[0] != targets:",
        "            elif w.shape[0] < 0:",
        ("py tests/python/test_nir.py::test_a_linear_whose_rows_are_not_its_targets_neurons_is_refused",),
    ),
    Rule(
        "nir.delay_length",
        "python/spikemap/nir.py",
        "    if x.size not in (1, n):",
        "    if x.size == 0 and n < 0:",
        ("py tests/python/test_nir.py::test_a_delay_node_of_another_length_is_refused_by_node",),
    ),
    Rule(
        "fidelity.shared_settings",
        "python/spikemap/fidelity.py",
        "        shared = {k: v for k, v in s.items() if k in exact_knobs}",
        '        shared = {k: v for k, v in s.items() if k in ("dim", "length_scale", "tiles")}',
        ("py tests/python/test_spiking_fidelity.py::test_settings_both_mappers_have_reach_the_exact_reference_too",),
    ),
    Rule(
        "fidelity.one_class_auc",
        "python/spikemap/fidelity.py",
        "        return math.nan if value is None else float(value)",
        "        return float(value)",
        ("py tests/python/test_spiking_fidelity.py::test_a_drive_that_observes_one_class_only_gives_nan_auc_not_a_crash",),
    ),
    Rule(
        "metrics.pearson_scaled",
        "src/metrics.rs",
        "        let scale = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));",
        "        let scale = 1.0f64;",
        ("cargo -p spikemap --lib pearson_is_in_range",
         "py tests/python/test_metrics.py::test_pearson_is_none_only_for_constant_input_and_stays_in_range"),
    ),
    Rule(
        "metrics.pearson_range",
        "src/metrics.rs",
        "    Some((sab / (saa.sqrt() * sbb.sqrt())).clamp(-1.0, 1.0))",
        "    Some(sab / (saa * sbb).sqrt())",
        ("cargo -p spikemap --lib pearson_is_in_range",),
    ),
    Rule(
        "geometry.ray_end_overflow",
        "src/geometry/scan.rs",
        "    if overflowed > 0 {",
        "    if overflowed > usize::MAX - 1 {",
        ("py tests/python/test_geometry.py::test_non_finite_fields_of_view_and_overflowing_rays_are_refused",),
    ),
    Rule(
        "bindings.fov_finite",
        "python/src/geometry.rs",
        "        if !value.is_finite() {",
        "        if value.is_nan() && value.is_finite() {",
        ("py tests/python/test_geometry.py::test_non_finite_fields_of_view_and_overflowing_rays_are_refused",),
    ),
    Rule(
        "geometry.cell_of_is_the_grids",
        "python/spikemap/geometry.py",
        "    return _cell_of(x, y, world_bounds, resolution)",
        "    x_min, _, y_min, _ = world_bounds\n    return int((x - x_min) // resolution), int((y - y_min) // resolution)",
        ("py tests/python/test_geometry.py::test_cell_of_is_the_mappers_cell",),
    ),
    Rule(
        "wrappers.record_latency_flag",
        "python/spikemap/wrappers.py",
        '        self.record_latency = flag(record_latency, "record_latency")',
        "        self.record_latency = bool(record_latency)",
        ("py tests/python/test_wrappers.py::test_record_latency_is_a_flag_not_a_truthy_value",),
    ),
    Rule(
        "mars.typed_counts",
        "python/spikemap/envs/mars.py",
        '            n_blocks=None if n_blocks is None else integer(n_blocks, "n_blocks"),',
        "            n_blocks=n_blocks,",
        ("py tests/python/test_mars_env.py::test_counts_are_integers_not_bools_or_floats",),
    ),
    Rule(
        "registration.typed_level",
        "python/spikemap/envs/__init__.py",
        '        other = integer(kwargs.pop("level", level), "level")',
        '        other = kwargs.pop("level", level)',
        ("py tests/python/test_mars_env.py::test_counts_are_integers_not_bools_or_floats",),
    ),
    Rule(
        "snn.integer_spike_ids",
        "python/spikemap/snn.py",
        '        if len(a) and a.dtype.kind not in "iu":',
        '        if len(a) and a.dtype.kind in "c":',
        ("py tests/python/test_snn.py::test_spike_statistics_refuse_what_they_would_miscount",),
    ),
    Rule(
        "snn.isi_min_spikes",
        "python/spikemap/snn.py",
        '    if integer(min_spikes, "min_spikes") < 2:',
        '    if integer(min_spikes, "min_spikes") < 1:',
        ("py tests/python/test_snn.py::test_spike_statistics_refuse_what_they_would_miscount",),
    ),
    Rule(
        "cli.demo_out_folder",
        "python/spikemap/demo.py",
        '    parser.add_argument("--out", type=output_dir, default=Path("out/demo"))',
        '    parser.add_argument("--out", type=Path, default=Path("out/demo"))',
        ("py tests/python/test_cli.py::test_an_out_path_that_is_a_file_is_an_argparse_error_before_any_work",),
    ),
    Rule(
        "rl.finished_run_kept",
        "python/spikemap/rl.py",
        '    if (Path(config.out) / "config.json").exists():',
        '    if (Path(config.out) / "config.json").is_fifo():',
        ("py tests/python/test_rl.py::test_training_into_a_finished_run_is_refused_and_leaves_it_whole",),
    ),
    Rule(
        "rl.numpy_values_stored",
        "python/spikemap/rl.py",
        "            setattr(self, name, number(getattr(self, name), name))",
        "            number(getattr(self, name), name)",
        ("py tests/python/test_rl.py::test_numpy_settings_train_and_write_the_run",),
    ),
    Rule(
        "store.folder_names",
        "python/spikemap/experiments/store.py",
        'or name.startswith(".") or name == SWEEP_FILE',
        "or name == SWEEP_FILE",
        ("py tests/python/test_experiments.py::test_experiment_names_that_are_not_a_sweep_s_own_folder_are_refused",),
    ),
    Rule(
        "checkpoints.discard_own_files",
        "python/spikemap/checkpoints.py",
        "    kept = folder / TRAINED_DIR\n    try:",
        "    import shutil\n    shutil.rmtree(folder / TRAINED_DIR, ignore_errors=True)\n    kept = folder / TRAINED_DIR\n    try:",
        ("py tests/python/test_checkpoints.py::test_a_checkpoint_folder_s_other_files_survive_the_run",),
    ),
    Rule(
        "checkpoints.progress_shape",
        "python/spikemap/checkpoints.py",
        '    needed = (("timesteps"',
        '    needed = () and (("timesteps"',
        ("py tests/python/test_checkpoints.py::test_a_malformed_progress_file_reads_as_no_progress",),
    ),
    Rule(
        "evaluation.episodes_cap",
        "python/spikemap/evaluation.py",
        "    if not 1 <= episodes <= MAX_EPISODES:",
        "    if not 1 <= episodes:",
        ("py tests/python/test_evaluation.py::test_evaluation_sizes_and_seeds_are_capped_before_any_episode",),
    ),
    Rule(
        "sweep.ctrl_c_abandons_the_queue",
        "python/spikemap/experiments/executors.py",
        "                _abandon(pool)",
        "                pool.shutdown(wait=True)",
        ("py tests/python/test_experiments.py::test_ctrl_c_stops_a_sweep_s_queued_runs_and_keeps_the_finished",),
        timeout_s=240,
    ),
    Rule(
        "scan.validated_by_every_mapper",
        "src/mapper/bhm.rs",
        "        scan.validate()?;\n",
        "",
        ("cargo -p spikemap --test scan_validation",),
        timeout_s=120,
        also=(("src/mapper/mod.rs", "        scan.validate()?;\n", ""),),
    ),
    Rule(
        "scan.vsa_interpolation_cap",
        "src/geometry/scan.rs",
        "        if self.interpolation > MAX_INTERPOLATION || total.is_none_or(|t| t > MAX_SCAN_POINTS) {",
        "        if total.is_none() {",
        ("cargo -p spikemap --test scan_validation",),
        timeout_s=120,
    ),
    Rule(
        "neurons.demodulator_table_cap",
        "neurons/src/demodulator.rs",
        "        if p > MAX_TABLE_STEPS {",
        "        if p > u64::MAX / 2 {",
        ("cargo -p spikemap-neurons --lib a_period_longer_than_the_table",),
    ),
    Rule(
        "snn.sorted_rows_cap",
        "src/snn/network.rs",
        "                if wanted && !sorted_fits {",
        "                if wanted && sorted_bytes == usize::MAX {",
        ("cargo -p spikemap --test snn_engine a_huge_dense_projection",),
    ),
    Rule(
        "snn.listed_synapses_cap",
        "src/snn/projection.rs",
        "        if n > MAX_LISTED_SYNAPSES {",
        "        if n > usize::MAX / 32 {",
        ("cargo -p spikemap --test snn_engine a_huge_dense_projection",),
    ),
    Rule(
        "snn.quantize_range_ends",
        "src/snn/noise.rs",
        "    let e = binary_exponent(x);",
        "    let e = x.abs().log2().floor() as i32 + 1;",
        ("cargo -p spikemap --lib payload_rounding_is_finite",),
    ),
    Rule(
        "neurons.resonator_angle_finite",
        "neurons/src/resonator.rs",
        "        if !angle.is_finite() {",
        "        if angle.is_nan() && angle.is_finite() {",
        ("cargo -p spikemap-neurons --lib a_frequency_whose_step_angle_overflows",),
    ),
    Rule(
        "snn.idle_runs_jump",
        "src/snn/network.rs",
        "            if !self.slot_busy.iter().any(|&b| b) && self.sched.wheel_is_empty() {",
        "            if false {",
        ("cargo -p spikemap --test snn_event an_idle_event_mode_run",),
        timeout_s=150,
    ),
    Rule(
        "vsa.loaded_memory_magnitude",
        "src/mapper/vsa_ogm.rs",
        "            .any(|v| !v.is_finite() || v.abs() > MAX_ABS_MEMORY)",
        "            .any(|v| !v.is_finite())",
        ("cargo -p spikemap --test vsa_ogm a_loaded_memory_beyond",),
    ),
    Rule(
        "vsa.loaded_memory_counts_as_filled",
        "src/mapper/vsa_plan.rs",
        "            let used = f == 1 || nonzero(g);",
        "            let used = f == 1;",
        ("cargo -p spikemap --test spiking_mapper a_loaded_memory_counts",),
    ),
    Rule(
        "mars.restored_ends_reachable",
        "src/envs/mars.rs",
        "        let unreachable = if done {",
        "        let unreachable: Option<&str> = if true { None } else if done {",
        ("cargo -p spikemap --lib a_state_no_episode_can_reach",),
    ),
    Rule(
        "racecar.restored_travel",
        "src/envs/racecar/mod.rs",
        "            .chain(place)\n",
        "            .chain(place.into_iter().filter(|_| false))\n",
        ("cargo -p spikemap --test racecar_env an_unreachable",),
    ),
]


def sh(cmd: str, limit: bool = False, timeout: float = TIMEOUT_S) -> tuple[int, str]:
    """Runs `cmd` in bash at the repository root; returns (rc, output tail)."""
    if limit:
        cmd = f"ulimit -v {MEMORY_LIMIT_KIB}; exec nice -n 5 {cmd}"
    env = dict(os.environ, HYPOTHESIS_PROFILE="ci",
               VIRTUAL_ENV=str(ROOT / ".venv"),
               PATH=f"{ROOT / '.venv' / 'bin'}:{os.environ['PATH']}")
    # A session of its own, so that a hung test and its parent (cargo) go
    # down together.
    proc = subprocess.Popen(["bash", "-c", cmd], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        return 124, (out or "")[-6000:] + "\n[timed out]"
    return proc.returncode, out[-6000:]


def build_extension() -> tuple[int, str]:
    return sh(f"{ROOT}/.venv/bin/maturin develop -m python/Cargo.toml", timeout=1800)


def run_test(spec: str, timeout_s: int = TIMEOUT_S) -> tuple[str, str]:
    """'fail', 'pass' or 'no build' for one test spec."""
    kind, args = spec.split(" ", 1)
    if kind == "cargo":
        rc, out = sh(f"cargo test --no-run {args}", timeout=1800)
        if rc != 0:
            return "no build", out
        rc, out = sh(f"cargo test {args}", limit=True, timeout=timeout_s)
    else:
        rc, out = sh(f"{PY} -m pytest -q -x -p no:cacheprovider {args}", limit=True, timeout=timeout_s)
    return ("pass" if rc == 0 else "fail"), out


def failing_tests(out: str) -> str:
    """The names of the failed tests in a cargo or pytest output tail."""
    if out.endswith("[timed out]"):
        return "timed out"
    block = re.search(r"failures:\n((?:    \S+\n)+)\ntest result", out)
    names = block.group(1).split() if block else re.findall(r"^FAILED (\S+)", out, re.M)
    if names:
        return ", ".join(n.split("/")[-1] for n in names)
    if any(s in out for s in ("memory allocation of", "handle_alloc_error", "Fatal Python error")):
        return "aborted"
    return "failed"


def needs_extension(rule: Rule) -> bool:
    rust = any(f.endswith(".rs") for f, _, _ in rule.edits())
    return rust and any(t.startswith("py ") for t in rule.tests)


def check(rule: Rule, log) -> str:
    for file, old, _ in rule.edits():
        count = (ROOT / file).read_text().count(old)
        if count != 1:
            return f"edit does not apply ({count} matches in {file})"
    for file, old, new in rule.edits():
        path = ROOT / file
        path.write_text(path.read_text().replace(old, new))
    try:
        if needs_extension(rule):
            rc, out = build_extension()
            if rc != 0:
                log.write(out + "\n")
                return "edit does not compile"
        results = []
        for spec in rule.tests:
            t0 = time.time()
            verdict, out = run_test(spec, rule.timeout_s)
            log.write(f"--- {rule.name}: {spec}: {verdict} ({time.time() - t0:.0f} s)\n{out}\n")
            log.flush()
            results.append((spec, verdict, out))
            if verdict == "fail":
                break
        failed = [(s, o) for s, v, o in results if v == "fail"]
        if failed:
            spec, out = failed[0]
            return f"caught by {spec.split()[0]}: {failing_tests(out)}"
        if any(v == "no build" for _, v, _ in results):
            return "edit does not compile"
        return "NOT CAUGHT"
    finally:
        files = sorted({f for f, _, _ in rule.edits()})
        subprocess.run(["git", "checkout", "--", *files], cwd=ROOT, check=True)
        forget_proptest_failures()


def forget_proptest_failures() -> None:
    """Drops the failing seeds proptest saved while a rule was disabled:
    replayed first by the next runs, they would catch later edits that the
    committed tests do not."""
    tracked = subprocess.run(["git", "ls-files", "*.proptest-regressions"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    if tracked:
        subprocess.run(["git", "checkout", "--", *tracked], cwd=ROOT, check=True)
    subprocess.run(["git", "clean", "-fq", "--", "proptest-regressions", "*.proptest-regressions"],
                   cwd=ROOT, check=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("prefixes", nargs="*", help="only rules whose name starts with one of these")
    p.add_argument("--baseline", action="store_true", help="run the tests without edits")
    p.add_argument("--log", default="target/rule_check.log")
    a = p.parse_args()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    if dirty:
        print(f"the work tree has changes; commit them first:\n{dirty}", file=sys.stderr)
        return 2
    rules = [r for r in RULES if not a.prefixes or any(r.name.startswith(x) for x in a.prefixes)]
    log_path = ROOT / a.log
    log_path.parent.mkdir(parents=True, exist_ok=True)
    missed = 0
    with open(log_path, "w") as log:
        if a.baseline:
            rc, out = build_extension()
            assert rc == 0, out
            for spec in sorted({t for r in rules for t in r.tests}):
                verdict, out = run_test(spec)
                log.write(f"--- baseline {spec}: {verdict}\n{out}\n")
                print(f"{verdict:5}  {spec}", flush=True)
                missed += verdict != "pass"
            return int(missed > 0)
        # The extension installed: None (not yet built here), "clean", or
        # "edited" (built by a rule with its edit applied).
        extension = None
        for rule in rules:
            t0 = time.time()
            python_tests = any(t.startswith("py ") for t in rule.tests)
            if python_tests and not needs_extension(rule) and extension != "clean":
                # Python tests of a Python edit run against the unedited
                # extension, not one an earlier rule built with its edit.
                rc, out = build_extension()
                assert rc == 0, out
                extension = "clean"
            if needs_extension(rule):
                extension = "edited"
            verdict = check(rule, log)
            missed += not verdict.startswith("caught")
            print(f"{rule.name:45} {verdict}  ({time.time() - t0:.0f} s)", flush=True)
        if extension == "edited":
            build_extension()  # the unedited extension again
    print(f"{len(rules) - missed} of {len(rules)} rules caught; log in {a.log}")
    return int(missed > 0)


if __name__ == "__main__":
    sys.exit(main())
