//! The spiking-neural-network simulator engine.
//!
//! Populations of one neuron model each (models from the
//! `spikemap-neurons` crate, state as structure-of-arrays), joined by
//! projections (dense, sparse CSR, one-to-one) with per-synapse weights and
//! integer delays, stepped on a fixed clock `dt`. Built explicitly with a
//! [`NetworkBuilder`]; run with [`Network::run`].
//!
//! # Order of operations within step `n` (the one place it is written down)
//!
//! 1. **Deliver** everything due at step `n` (ring slot `n mod R`):
//!    per-event targets get `receive(value)` once per event, in ring order
//!    (see below); accumulated targets get the per-channel sum of their
//!    slot, added before the update. The slot is then cleared.
//! 2. **Update** every neuron over `(t_n, t_{n+1}]` with the model's exact
//!    step (populations in creation order; within one, neurons in parallel
//!    chunks on the thread team, [`NetworkBuilder::threads`]).
//! 3. **Threshold** and 4. **reset** (inside the model's step); a spike is
//!    labelled step `n` (spike times are quantised to dt).
//! 5. **Record**: spike recorders append the step's spikes (by population,
//!    then neuron index); state recorders sample after the reset.
//! 6. **Emit**: each population's spikes pass its [`Noise`] (drop-out, then
//!    jitter), then every outgoing projection, in creation order, adds
//!    `weight x payload` into the target's ring at slot `(n + d) mod R` for
//!    a synapse of delay `d` (`d >= 1`, so the input is delivered at the
//!    start of step `n + d`). Shortcut: a delay-1 projection (without
//!    jitter) into a model whose input is a plain addition to a state
//!    variable (LIF, resonator; `NeuronModel::ADDITIVE_INPUT`) adds
//!    straight into that variable now, which nothing can tell apart from
//!    delivery at the start of step `n + 1` except the rounding order:
//!    each synapse's value is added on its own, as Brian2 does, instead of
//!    being summed in the ring first.
//!    A population whose ring outgrows the caches receives its delayed
//!    inputs by delay-sorted delivery instead ([`sorted`], chosen by
//!    [`NetworkBuilder::delivery`]): its spikes wait as cursors into
//!    delay-sorted rows and add into the due row at the start of step
//!    `n + d`, the same values in the same order as through the ring.
//!
//! A delay of 1 step is Brian2's `delay = 0 ms` (the spike acts on the
//! next update); Brian2's delay `k dt` is `d = k + 1` here.
//!
//! **Windowed runs** ([`window`]): a feed-forward clock-mode network (no
//! cycle among its projections, none on the delay-1 shortcut) is run
//! population after population over windows of several sub-windows of
//! `d_max + 1` steps, each population taking the window's spikes of its
//! sources before it steps: the order above, and so every spike and state,
//! is kept bit for bit (a target cell receives the same additions in the
//! same order), while a target whose inputs are all dense projections
//! steps block of neurons by block with the block's ring cells in cache.
//! Rings then have `2 d_max + 1` slots.
//!
//! Event order within a slot (for per-event targets): by emission step,
//! then projection creation order, then source neuron index, then synapse
//! order within the source's row. It does not depend on the thread count.
//!
//! # Integration modes ([`Mode`])
//!
//! * **Clock**: every neuron of every population is stepped at every step
//!   (dense drive: the CUBA LIF network, Poisson sources).
//! * **Event**: every model in the network is
//!   [`NeuronModel::EVENT_DRIVEN`]: its input-free state has a closed form
//!   between events ([`NeuronModel::advance`]) and its next spike can be
//!   predicted ([`NeuronModel::next_spike`]). A neuron is touched only in
//!   a step in which an input reaches it or its predicted spike is due;
//!   inputs wait in the delay ring as sparse lists, predicted spikes in a
//!   timing wheel, and steps in which nothing happens are skipped, so the
//!   cost follows the synaptic events, not neurons x steps. The order of
//!   operations above is kept (touched neurons stepped in index order),
//!   so both modes give the same spikes: bitwise for every model whose
//!   state changes only at events, and to float rounding of the closed-form
//!   rotation for resonators (the same spike steps except where `Im z`
//!   lies within rounding of 0 at a step boundary); LIF repeats its step
//!   over every scheduled gap (at most
//!   [`LOOKAHEAD_STEPS`](spikemap_neurons::lif::LOOKAHEAD_STEPS)), so it
//!   is bitwise too but for the closed-form decay over a gap after a proof
//!   that no spike can come. Runs on one thread.
//! * **Auto** (default): event when every model can, none is LIF (LIF
//!   networks such as CUBA are driven at every step, where the clock mode
//!   is faster) and no projection is dense (all-to-all drive reaches every
//!   target from every spike), else clock.
//!
//! Host input: [`Network::inject`] schedules spikes of a population
//! (normally a [`SpikeInput`]) at given steps; they are emitted after the
//! population's own spikes of that step. The engine counts spikes,
//! dropped spikes, synaptic events and neuron updates per population
//! ([`Network::stats`]).
//!
//! # Delivery kinds
//!
//! * Accumulated (linear targets: LIF, resonator): one `f64` per slot,
//!   channel and neuron; `R` = longest delay (plus jitter) + 1 slots
//!   (clock mode; the event mode keeps sparse lists and sums them per
//!   target and channel in ring order when the slot is due).
//! * Per event (phase operators, whose handlers read their own state): one
//!   list of `(target, channel, value)` per slot.
//!
//! # Determinism
//!
//! Random streams (Poisson sources, noise) are seeded per population and
//! per neuron with [`crate::rng::Rng::stream`], and parallel work is split
//! over targets, never over additions into one value, so results are
//! bitwise identical at any thread count.
//!
//! # Phase codes
//!
//! Every phase-coded population shares one cycle of `P = period / dt`
//! steps with origin at step 0. A complex weight `r e^{i 2 pi theta}` is a
//! synapse of delay [`phase_to_delay`]`(theta, P)` (in `[1, P]`) and weight
//! `r`; the ring then needs at least `P + 1` slots, i.e. one full cycle.

mod event;
mod network;
mod noise;
mod population;
mod projection;
mod recorder;
pub mod sorted;
mod team;
pub mod window;

pub use network::{
    Mode, Network, NetworkBuilder, NetworkStats, PopId, PopulationInfo, PopulationStats, ProjId,
    ProjectionInfo, SpikeRecId, StateRecId, DEFAULT_PARALLEL_MIN_NEURONS, MAX_DELAY_STEPS,
    MAX_DT_MS, MAX_POPULATION, MAX_RECORDED_SPIKES, MAX_RECORDED_STATE_VALUES, MAX_RING_BYTES,
    MAX_RUN_STEPS, MAX_THREADS, MIN_DT_MS,
};
pub use noise::{quantize_significant, Noise, MAX_SIGNIFICANT_BITS};
pub use projection::{Connectivity, Delays, Weights, MAX_LISTED_SYNAPSES, MAX_RANDOM_SYNAPSES};
pub use recorder::{SpikeRecord, StateRecord};
pub use sorted::{Delivery, SORTED_MIN_RING_BYTES};
pub use spikemap_neurons::phase::{
    phase_to_delay, phase_to_position, position_to_phase, signed_position,
};
pub use spikemap_neurons::{
    CubaLif, Demodulator, FractionalBinder, LifParams, NeuronModel, PeriodicSource, PhaseDiff,
    PhaseMult, PhaseSum, PoissonSource, Quadrature, RateReadout, Relay, Resonator, ResonatorParams,
    SpikeInput, SpikeTimesSource,
};
pub use window::WINDOW_MAX_EXTRA_BYTES;
