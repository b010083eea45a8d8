//! Python bindings of the simulator engine (`spikemap._core.Network`).
//!
//! One pyclass wraps the builder until the first run, then the built
//! network; every fallible call maps its error with `errors::to_py`.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use spikemap::snn::{
    Connectivity, CubaLif, Delays, Delivery, Demodulator, FractionalBinder, LifParams, Mode,
    Network as RsNetwork, NetworkBuilder, NeuronModel, Noise, PeriodicSource, PhaseDiff, PhaseMult,
    PhaseSum, PoissonSource, PopId, ProjId, Quadrature, RateReadout, Relay, Resonator,
    ResonatorParams, SpikeInput, SpikeRecId, SpikeTimesSource, StateRecId, Weights,
};

use crate::convert::{floats as array, Floats};
use crate::errors::{invalid_parameter, shape_error, to_py};
use spikemap_python_macros::guarded;

enum Inner {
    Building(Box<NetworkBuilder>),
    Built(Box<RsNetwork>),
    Poisoned,
}

/// A spiking network: populations, projections and recorders, then `run`.
///
/// Add every population, projection and recorder first; the first `run`
/// builds the network (delay rings, thread team), after which only state can
/// be read and set. Times are steps of `dt_ms`; see `spikemap.snn` for the
/// order of operations within a step.
///
/// Example:
///     >>> import numpy as np
///     >>> from spikemap.snn import Network
///     >>> net = Network(dt_ms=0.1)
///     >>> src = net.add_spike_times("in", [[1.0, 2.0, 3.0]])
///     >>> lif = net.add_lif("lif", 1, v_rest_mv=-70.0, v_init_mv=-70.0)
///     >>> _ = net.connect_dense(src, lif, "exc", weights=100.0, delays=1)
///     >>> rec = net.record_spikes(lif)
///     >>> net.run_ms(50.0)
///     >>> ids, steps, payloads = net.spikes(rec)
///     >>> len(steps) > 0
///     True
#[pyclass(unsendable, module = "spikemap._core", name = "Network")]
pub struct PyNetwork {
    inner: Inner,
    /// Construction parameters of each population, by name, as the add_*
    /// call gave them (read back by `population_params` for export).
    params: Vec<Params>,
}

type Params = Vec<(&'static str, f64)>;

fn floats(values: &Floats<'_>) -> Vec<f64> {
    values.as_array().iter().copied().collect()
}

/// Array argument `name` as a flat list of floats.
fn float_list(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    Ok(floats(&array(obj, name)?))
}

/// Array argument `name` as whole numbers in `[0, hi]` (indices, steps).
fn indices(obj: &Bound<'_, PyAny>, name: &str, hi: f64) -> PyResult<Vec<u64>> {
    whole(&float_list(obj, name)?, name, 0.0, hi)
}

fn whole(values: &[f64], name: &str, lo: f64, hi: f64) -> PyResult<Vec<u64>> {
    values
        .iter()
        .map(|&v| {
            if v.fract() == 0.0 && v >= lo && v <= hi {
                Ok(v as u64)
            } else {
                Err(invalid_parameter(format!(
                    "invalid parameter `{name}`: {v} is not a whole number in [{lo}, {hi}]"
                )))
            }
        })
        .collect()
}

/// Checks that a per-synapse array has exactly `shape` (a scalar is uniform).
fn check_shape(name: &str, a: &Floats<'_>, shape: &[usize]) -> PyResult<()> {
    if a.ndim() == 0 || a.shape() == shape {
        Ok(())
    } else {
        Err(shape_error(format!(
            "`{name}` has shape {:?}; this projection needs a scalar or shape {shape:?}",
            a.shape()
        )))
    }
}

fn weights_of(w: &Floats<'_>) -> Weights {
    if w.ndim() == 0 {
        Weights::Uniform(w.as_array().iter().copied().next().unwrap_or(0.0))
    } else {
        Weights::PerSynapse(floats(w))
    }
}

fn delays_of(d: &Floats<'_>) -> PyResult<Delays> {
    let v = floats(d);
    if d.ndim() == 0 {
        let s = whole(&v, "delays", 1.0, 65535.0)?;
        Ok(Delays::Uniform(s[0]))
    } else {
        let s = whole(&v, "delays", 1.0, 65535.0)?;
        Delays::from_steps(&s).map_err(to_py)
    }
}

impl PyNetwork {
    /// Adds a population and keeps its construction parameters.
    fn add<M: NeuronModel>(
        &mut self,
        name: &str,
        n: usize,
        model: M,
        params: Params,
    ) -> PyResult<usize> {
        let id = self
            .builder()?
            .add_population(name, n, model)
            .map(|p| p.0)
            .map_err(to_py)?;
        self.params.push(params);
        Ok(id)
    }

    fn builder(&mut self) -> PyResult<&mut NetworkBuilder> {
        match &mut self.inner {
            Inner::Building(b) => Ok(b),
            _ => Err(invalid_parameter(
                "the network has been built (by its first run): populations, projections and recorders \
                 must be added before",
            )),
        }
    }

    fn built(&mut self) -> PyResult<&mut RsNetwork> {
        if let Inner::Building(_) = self.inner {
            let inner = std::mem::replace(&mut self.inner, Inner::Poisoned);
            let Inner::Building(b) = inner else {
                unreachable!()
            };
            match b.build() {
                Ok(net) => self.inner = Inner::Built(Box::new(net)),
                Err(e) => return Err(to_py(e)),
            }
        }
        match &mut self.inner {
            Inner::Built(n) => Ok(n),
            _ => Err(invalid_parameter("the network failed to build")),
        }
    }

    fn built_ref(&self) -> PyResult<&RsNetwork> {
        match &self.inner {
            Inner::Built(n) => Ok(n),
            _ => Err(invalid_parameter(
                "the network has not run yet (call run or build first)",
            )),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn connect(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        conn: Connectivity,
        weights: &Bound<'_, PyAny>,
        delays: &Bound<'_, PyAny>,
        shape: Option<&[usize]>,
    ) -> PyResult<usize> {
        let (weights, delays) = (&array(weights, "weights")?, &array(delays, "delays")?);
        if let Some(shape) = shape {
            check_shape("weights", weights, shape)?;
            check_shape("delays", delays, shape)?;
        }
        let (weights, delays) = (weights_of(weights), delays_of(delays)?);
        let b = self.builder()?;
        b.connect(PopId(pre), PopId(post), channel, conn, weights, delays)
            .map(|p| p.0)
            .map_err(to_py)
    }
}

#[guarded]
#[pymethods]
impl PyNetwork {
    /// Creates an empty network stepped at `dt_ms`.
    ///
    /// `seed` seeds every random stream (Poisson sources, noise); `threads`
    /// is the size of the network's thread team (results do not depend on
    /// it; a network copied into a forked child starts its own at its first
    /// run); `max_delay_steps` caps the delay ring (`None`: the most,
    /// `MAX_DELAY_STEPS`); populations smaller than `parallel_min_neurons`
    /// (`None`: `DEFAULT_PARALLEL_MIN_NEURONS`) are updated on one thread.
    /// `mode` is
    /// `"clock"` (every neuron every step), `"event"` (a neuron is touched
    /// only when an input reaches it or its predicted spike is due; every
    /// model must support it; all but Poisson sources do) or `"auto"` (event
    /// when every model can, none is LIF and no projection is dense):
    /// the same spikes either way. `delivery` is how the clock mode brings
    /// delayed inputs to a population: `"ring"` (an accumulation ring of
    /// `delay + 1` slots), `"sorted"` (delay-sorted rows, for rings far
    /// larger than the caches) or `"auto"` (sorted for rings of at least 16
    /// MiB, in networks that run step by step): bitwise the same results.
    /// `windowed` (default true) lets a feed-forward clock-mode network run
    /// population after population over windows of steps
    /// (`spikemap::snn::window`; rings of twice the longest delay + 1):
    /// bitwise the same results, faster for dense delayed projections;
    /// false runs every network step by step. `max_recorded_spikes`
    /// (default `MAX_RECORDED_SPIKES`, 2^28) caps the spikes the spike
    /// recorders hold together: a `run` that reaches it stops recording
    /// and raises `InvalidParameterError` at the end of its current slice
    /// (the spikes recorded so far are kept; `clear_records` makes room).
    #[new]
    #[pyo3(signature = (dt_ms=0.1, seed=0, threads=1, max_delay_steps=None, parallel_min_neurons=None, mode="auto", delivery="auto", windowed=true, max_recorded_spikes=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dt_ms: f64,
        seed: u64,
        threads: usize,
        max_delay_steps: Option<u64>,
        parallel_min_neurons: Option<usize>,
        mode: &str,
        delivery: &str,
        windowed: bool,
        max_recorded_spikes: Option<usize>,
    ) -> PyResult<Self> {
        let mut b = NetworkBuilder::new(dt_ms).map_err(to_py)?;
        b.seed(seed)
            .mode(Mode::from_name(mode).map_err(to_py)?)
            .delivery(Delivery::from_name(delivery).map_err(to_py)?)
            .windowed(windowed);
        b.threads(threads).map_err(to_py)?;
        if let Some(steps) = max_delay_steps {
            b.max_delay_steps(steps).map_err(to_py)?;
        }
        if let Some(n) = parallel_min_neurons {
            b.parallel_min_neurons(n);
        }
        if let Some(n) = max_recorded_spikes {
            b.max_recorded_spikes(n);
        }
        Ok(PyNetwork {
            inner: Inner::Building(Box::new(b)),
            params: Vec::new(),
        })
    }

    /// Adds `n` LIF neurons with exponential current synapses (channels
    /// `"exc"`, `"inh"`; state `v`, `i_e`, `i_i`, `refractory`). Returns the
    /// population id. Defaults are the CUBA benchmark's neuron.
    #[pyo3(signature = (name, n, tau_m_ms=20.0, v_rest_mv=-49.0, v_th_mv=-50.0, v_reset_mv=-60.0, t_ref_ms=5.0,
                        tau_e_ms=5.0, tau_i_ms=10.0, v_init_mv=-60.0),
           text_signature = "($self, name, n, tau_m_ms=20.0, v_rest_mv=-49.0, v_th_mv=-50.0, v_reset_mv=-60.0, t_ref_ms=5.0, tau_e_ms=5.0, tau_i_ms=10.0, v_init_mv=-60.0)")]
    #[allow(clippy::too_many_arguments)]
    fn add_lif(
        &mut self,
        name: &str,
        n: usize,
        tau_m_ms: f64,
        v_rest_mv: f64,
        v_th_mv: f64,
        v_reset_mv: f64,
        t_ref_ms: f64,
        tau_e_ms: f64,
        tau_i_ms: f64,
        v_init_mv: f64,
    ) -> PyResult<usize> {
        let model = CubaLif::new(LifParams {
            tau_m_ms,
            v_rest_mv,
            v_th_mv,
            v_reset_mv,
            t_ref_ms,
            tau_e_ms,
            tau_i_ms,
            v_init_mv,
        });
        let params = vec![
            ("tau_m_ms", tau_m_ms),
            ("v_rest_mv", v_rest_mv),
            ("v_th_mv", v_th_mv),
            ("v_reset_mv", v_reset_mv),
            ("t_ref_ms", t_ref_ms),
            ("tau_e_ms", tau_e_ms),
            ("tau_i_ms", tau_i_ms),
            ("v_init_mv", v_init_mv),
        ];
        self.add(name, n, model, params)
    }

    /// Adds `n` resonate-and-fire neurons (channels `"re"`, `"im"`; state
    /// `re`, `im`, `gate`). `tau_ms=inf` is undamped. They fire at the
    /// upward zero crossing of their phase when |z| > `v_th` and `gate` > 0
    /// (1 by default), with payload |z|.
    #[pyo3(signature = (name, n, freq_hz, tau_ms=f64::INFINITY, v_th=0.0),
           text_signature = "($self, name, n, freq_hz, tau_ms=math.inf, v_th=0.0)")]
    fn add_resonator(
        &mut self,
        name: &str,
        n: usize,
        freq_hz: f64,
        tau_ms: f64,
        v_th: f64,
    ) -> PyResult<usize> {
        let model = Resonator::new(ResonatorParams {
            freq_hz,
            tau_ms,
            v_th,
        });
        let params = vec![("freq_hz", freq_hz), ("tau_ms", tau_ms), ("v_th", v_th)];
        self.add(name, n, model, params)
    }

    /// Adds `n` one-shot fractional binders on a cycle of `period_ms`
    /// (channels `"axis"`: latches the cycle position x of the spike;
    /// `"alpha"`: a graded spike of value alpha makes it fire once at
    /// position round(alpha signed(x)) mod P; state `axis`, `fire_at`).
    fn add_fractional_binder(&mut self, name: &str, n: usize, period_ms: f64) -> PyResult<usize> {
        let params = vec![("period_ms", period_ms)];
        self.add(name, n, FractionalBinder::new(period_ms), params)
    }

    /// Adds `n` gated quadrature demodulators on a cycle of `period_ms`
    /// (channel `"in"`; state `acc`, `fire_at`): an input of value a at
    /// step n adds a cos(2 pi (n + offset_steps) / P) to `acc` (a sin(...)
    /// with `quadrature=True`); at step `fire_at` (set by the host, -1:
    /// never) the neuron fires `acc` as one graded spike and resets.
    #[pyo3(signature = (name, n, period_ms, offset_steps=0.0, quadrature=false))]
    fn add_demodulator(
        &mut self,
        name: &str,
        n: usize,
        period_ms: f64,
        offset_steps: f64,
        quadrature: bool,
    ) -> PyResult<usize> {
        let q = if quadrature {
            Quadrature::Quadrature
        } else {
            Quadrature::InPhase
        };
        let params = vec![
            ("period_ms", period_ms),
            ("offset_steps", offset_steps),
            ("quadrature", f64::from(u8::from(quadrature))),
        ];
        self.add(
            name,
            n,
            Demodulator::new(period_ms, offset_steps, q),
            params,
        )
    }

    /// Adds `n` rate-coded readouts (channel `"in"`; state `u`, `gain`, `v`,
    /// `anchor`, `win_start`, `win_end`): inputs add to `u`; in the window
    /// `[win_start, win_end)` the soma fires +1/-1 spikes at the rate
    /// `gain u` (a signed count `round(L gain u)` over L window steps).
    fn add_rate_readout(&mut self, name: &str, n: usize) -> PyResult<usize> {
        self.add(name, n, RateReadout::new(), Vec::new())
    }

    /// Adds `n` relays (channel `"in"`; state `sum`, `armed`): each passes a
    /// spike on in the step it arrives, payload kept, so chains of relays
    /// build delays longer than a chip's maximum.
    fn add_relay(&mut self, name: &str, n: usize) -> PyResult<usize> {
        self.add(name, n, Relay::new(), Vec::new())
    }

    /// Adds `n` host-input neurons: they fire only when `inject` says so.
    fn add_spike_input(&mut self, name: &str, n: usize) -> PyResult<usize> {
        self.add(name, n, SpikeInput, Vec::new())
    }

    /// Adds `n` phase-sum (binding) neurons on a cycle of `period_ms`
    /// (channels `"a"`, `"b"`): output phase (a + b) mod 1.
    fn add_phase_sum(&mut self, name: &str, n: usize, period_ms: f64) -> PyResult<usize> {
        self.add(
            name,
            n,
            PhaseSum::new(period_ms),
            vec![("period_ms", period_ms)],
        )
    }

    /// Adds `n` phase-difference (unbinding) neurons (channels `"a"`, `"b"`):
    /// output phase (a - b) mod 1.
    fn add_phase_diff(&mut self, name: &str, n: usize, period_ms: f64) -> PyResult<usize> {
        self.add(
            name,
            n,
            PhaseDiff::new(period_ms),
            vec![("period_ms", period_ms)],
        )
    }

    /// Adds `n` fractional-binding neurons (channel `"in"`): output phase
    /// alpha x signed(phase), signed phase in [-1/2, 1/2).
    fn add_phase_mult(
        &mut self,
        name: &str,
        n: usize,
        period_ms: f64,
        alpha: f64,
    ) -> PyResult<usize> {
        let params = vec![("period_ms", period_ms), ("alpha", alpha)];
        self.add(name, n, PhaseMult::new(period_ms, alpha), params)
    }

    /// Adds periodic sources, one per entry of `phases` (cycles): one spike
    /// per cycle of `period_ms` at that phase, payload `payloads[i]` (1 by
    /// default), active in [`start_ms`, `stop_ms`).
    #[pyo3(signature = (name, phases, period_ms, payloads=None, start_ms=0.0, stop_ms=f64::INFINITY),
           text_signature = "($self, name, phases, period_ms, payloads=None, start_ms=0.0, stop_ms=math.inf)")]
    fn add_periodic(
        &mut self,
        name: &str,
        phases: &Bound<'_, PyAny>,
        period_ms: f64,
        payloads: Option<&Bound<'_, PyAny>>,
        start_ms: f64,
        stop_ms: f64,
    ) -> PyResult<usize> {
        let phases = float_list(phases, "phases")?;
        let n = phases.len();
        let mut model = PeriodicSource::new(period_ms, phases).active_between(start_ms, stop_ms);
        if let Some(p) = payloads {
            model = model.with_payloads(float_list(p, "payloads")?);
        }
        let params = vec![
            ("period_ms", period_ms),
            ("start_ms", start_ms),
            ("stop_ms", stop_ms),
        ];
        self.add(name, n, model, params)
    }

    /// Adds `n` Poisson sources at `rate_hz` (state `rate_hz`, settable per
    /// neuron), seeded from the network seed.
    fn add_poisson(&mut self, name: &str, n: usize, rate_hz: f64) -> PyResult<usize> {
        self.add(
            name,
            n,
            PoissonSource::new(rate_hz),
            vec![("rate_hz", rate_hz)],
        )
    }

    /// Adds one source per list in `times_ms`, replaying those spike times
    /// (ms, sorted, quantised to the nearest step).
    fn add_spike_times(&mut self, name: &str, times_ms: Vec<Vec<f64>>) -> PyResult<usize> {
        let n = times_ms.len();
        self.add(
            name,
            n,
            SpikeTimesSource::from_times_ms(times_ms),
            Vec::new(),
        )
    }

    /// All-to-all projection into `channel` of `post`. `weights` and
    /// `delays` (steps, >= 1) are scalars or arrays of shape exactly
    /// (n_pre, n_post). Returns the projection id.
    fn connect_dense(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        weights: &Bound<'_, PyAny>,
        delays: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let shape = [self.len_of(pre)?, self.len_of(post)?];
        self.connect(
            pre,
            post,
            channel,
            Connectivity::Dense,
            weights,
            delays,
            Some(&shape),
        )
    }

    /// One-to-one projection (equal sizes); weights/delays scalars or (n,).
    fn connect_one_to_one(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        weights: &Bound<'_, PyAny>,
        delays: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let shape = [self.len_of(pre)?];
        self.connect(
            pre,
            post,
            channel,
            Connectivity::OneToOne,
            weights,
            delays,
            Some(&shape),
        )
    }

    /// Block-diagonal projection: `blocks` equal blocks, source block b
    /// all-to-all to target block b, every block with the same local
    /// weights and delays (scalars or arrays of shape (n_pre / blocks,
    /// n_post / blocks)).
    #[allow(clippy::too_many_arguments)]
    fn connect_blocks(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        blocks: usize,
        weights: &Bound<'_, PyAny>,
        delays: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let (np, nq) = (self.len_of(pre)?, self.len_of(post)?);
        if blocks == 0 || np % blocks != 0 || nq % blocks != 0 {
            return Err(shape_error(format!(
                "{blocks} diagonal blocks do not divide {np} sources and {nq} targets"
            )));
        }
        let shape = [np / blocks, nq / blocks];
        let conn = Connectivity::BlockDiagonal { blocks };
        self.connect(pre, post, channel, conn, weights, delays, Some(&shape))
    }

    /// Sparse projection from the synapse list (`pre_idx[k]`,
    /// `post_idx[k]`); weights/delays scalars or one per synapse.
    #[allow(clippy::too_many_arguments)]
    fn connect_sparse(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        pre_idx: &Bound<'_, PyAny>,
        post_idx: &Bound<'_, PyAny>,
        weights: &Bound<'_, PyAny>,
        delays: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let pi = indices(pre_idx, "pre_idx", u32::MAX as f64)?;
        let po = indices(post_idx, "post_idx", u32::MAX as f64)?;
        let m = pi.len();
        let conn = Connectivity::Pairs {
            pre: pi.into_iter().map(|x| x as u32).collect(),
            post: po.into_iter().map(|x| x as u32).collect(),
        };
        self.connect(pre, post, channel, conn, weights, delays, Some(&[m]))
    }

    /// Random projection: every pair (i, j), i in [pre_start, pre_stop),
    /// is a synapse with probability `p` (seeded by `seed`), drawn in time
    /// proportional to the synapses (see `Connectivity::bernoulli`); at
    /// most `MAX_RANDOM_SYNAPSES` expected.
    #[pyo3(signature = (pre, post, channel, p, seed, weights, delays, pre_start=0, pre_stop=None))]
    #[allow(clippy::too_many_arguments)]
    fn connect_random(
        &mut self,
        pre: usize,
        post: usize,
        channel: &str,
        p: f64,
        seed: u64,
        weights: f64,
        delays: u64,
        pre_start: u32,
        pre_stop: Option<u32>,
    ) -> PyResult<usize> {
        let b = self.builder()?;
        let n_pre = b_len(b, pre)?;
        let n_post = b_len(b, post)?;
        let stop = pre_stop.unwrap_or(n_pre as u32);
        if pre_start > stop || stop as usize > n_pre {
            return Err(invalid_parameter(format!(
                "invalid parameter `pre_stop`: source range [{pre_start}, {stop}) outside 0..{n_pre}"
            )));
        }
        let conn =
            Connectivity::bernoulli(pre_start..stop, n_post as u32, p, seed).map_err(to_py)?;
        self.builder()?
            .connect(
                PopId(pre),
                PopId(post),
                channel,
                conn,
                Weights::Uniform(weights),
                Delays::Uniform(delays),
            )
            .map(|p| p.0)
            .map_err(to_py)
    }

    /// Transmission noise on `pop`'s outgoing spikes: each spike is dropped
    /// with probability `drop_prob`, else its delays shift by a jitter
    /// uniform in [-jitter_ms, jitter_ms] rounded to whole steps (delays
    /// clamped to >= 1 step); `payload_bits` > 0 rounds graded payloads to
    /// that many significant bits.
    #[pyo3(signature = (pop, jitter_ms=0.0, drop_prob=0.0, payload_bits=0))]
    fn set_noise(
        &mut self,
        pop: usize,
        jitter_ms: f64,
        drop_prob: f64,
        payload_bits: u8,
    ) -> PyResult<()> {
        self.builder()?
            .set_noise(
                PopId(pop),
                Noise {
                    jitter_ms,
                    drop_prob,
                    payload_bits,
                },
            )
            .map_err(to_py)?;
        let p = &mut self.params[pop];
        p.retain(|(k, _)| !k.starts_with("noise_"));
        p.extend([
            ("noise_jitter_ms", jitter_ms),
            ("noise_drop_prob", drop_prob),
            ("noise_payload_bits", f64::from(payload_bits)),
        ]);
        Ok(())
    }

    /// Schedules host spikes of `pop`: neuron `neurons[i]` fires at step
    /// `steps[i]` (>= the current step) with payload `payloads[i]` (1 when
    /// omitted). Builds the network if needed.
    #[pyo3(signature = (pop, neurons, steps, payloads=None))]
    fn inject(
        &mut self,
        pop: usize,
        neurons: &Bound<'_, PyAny>,
        steps: &Bound<'_, PyAny>,
        payloads: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let ids = indices(neurons, "neurons", u32::MAX as f64)?;
        let st = indices(steps, "steps", 2f64.powi(53))?;
        let pl = match payloads {
            Some(p) => float_list(p, "payloads")?,
            None => vec![1.0; ids.len()],
        };
        if st.len() != ids.len() || pl.len() != ids.len() {
            return Err(shape_error(format!(
                "neurons, steps and payloads have {}, {} and {} entries",
                ids.len(),
                st.len(),
                pl.len()
            )));
        }
        let spikes: Vec<(u32, u64, f64)> = ids
            .iter()
            .zip(&st)
            .zip(&pl)
            .map(|((&i, &s), &p)| (i as u32, s, p))
            .collect();
        self.built()?.inject(PopId(pop), &spikes).map_err(to_py)
    }

    /// Engine counters: `{"steps", "active_steps", "populations": [{"name",
    /// "spikes", "dropped", "events", "updates"}, ...]}` (builds the network
    /// if needed).
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let net = self.built()?;
        let s = net.stats().clone();
        let d = PyDict::new(py);
        d.set_item("steps", s.steps)?;
        d.set_item("active_steps", s.active_steps)?;
        let pops = pyo3::types::PyList::empty(py);
        for (k, p) in s.populations.iter().enumerate() {
            let e = PyDict::new(py);
            e.set_item("name", net.population(PopId(k)).map_err(to_py)?.name)?;
            e.set_item("spikes", p.spikes)?;
            e.set_item("dropped", p.dropped)?;
            e.set_item("events", p.events)?;
            e.set_item("updates", p.updates)?;
            pops.append(e)?;
        }
        d.set_item("populations", pops)?;
        Ok(d)
    }

    /// Sets every engine counter to 0.
    fn reset_stats(&mut self) -> PyResult<()> {
        self.built()?.reset_stats();
        Ok(())
    }

    /// The integration mode in use: "clock" or "event" ("auto" before build).
    #[getter]
    fn mode(&self) -> &'static str {
        match &self.inner {
            Inner::Built(n) => n.mode().name(),
            _ => Mode::Auto.name(),
        }
    }

    /// Records every spike of `pop`; returns the recorder id.
    fn record_spikes(&mut self, pop: usize) -> PyResult<usize> {
        self.builder()?
            .record_spikes(PopId(pop))
            .map(|r| r.0)
            .map_err(to_py)
    }

    /// Samples `var` of `neurons` of `pop` after every `every_steps`-th step.
    #[pyo3(signature = (pop, var, neurons, every_steps=1))]
    fn record_state(
        &mut self,
        pop: usize,
        var: &str,
        neurons: &Bound<'_, PyAny>,
        every_steps: u64,
    ) -> PyResult<usize> {
        let ids = indices(neurons, "neurons", u32::MAX as f64)?;
        let ids: Vec<u32> = ids.into_iter().map(|x| x as u32).collect();
        self.builder()?
            .record_state(PopId(pop), var, &ids, every_steps)
            .map(|r| r.0)
            .map_err(to_py)
    }

    /// Sets state variable `var` of every neuron of `pop`, or (after build,
    /// with `first`) of neurons `first .. first + len(values)`.
    #[pyo3(signature = (pop, var, values, first=None))]
    fn set_state(
        &mut self,
        pop: usize,
        var: &str,
        values: &Bound<'_, PyAny>,
        first: Option<usize>,
    ) -> PyResult<()> {
        let v = float_list(values, "values")?;
        match &mut self.inner {
            Inner::Building(b) if first.is_none() => {
                b.set_state(PopId(pop), var, &v).map_err(to_py)
            }
            Inner::Building(_) => Err(invalid_parameter(
                "`first` needs a built network (call build first)",
            )),
            Inner::Built(n) => n
                .set_state_range(PopId(pop), var, first.unwrap_or(0), &v)
                .map_err(to_py),
            Inner::Poisoned => Err(invalid_parameter("the network failed to build")),
        }
    }

    /// Current values of state variable `var` of `pop` (builds the network
    /// if it has not run yet).
    fn get_state<'py>(
        &mut self,
        py: Python<'py>,
        pop: usize,
        var: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let net = self.built()?;
        Ok(net.state(PopId(pop), var).map_err(to_py)?.into_pyarray(py))
    }

    /// Builds the network now (the first `run` does it otherwise).
    fn build(&mut self) -> PyResult<()> {
        self.built().map(|_| ())
    }

    /// Runs `steps` steps (the GIL is released meanwhile; Ctrl-C stops the
    /// run between slices of about a tenth of a second, keeping the steps
    /// already run).
    fn run(&mut self, py: Python<'_>, steps: u64) -> PyResult<()> {
        let net = self.built()?;
        run_interruptibly(py, net, steps)
    }

    /// Runs for `duration_ms`, rounded to whole steps (interruptible as `run`).
    fn run_ms(&mut self, py: Python<'_>, duration_ms: f64) -> PyResult<()> {
        let net = self.built()?;
        let steps = net.steps_for_ms(duration_ms).map_err(to_py)?;
        run_interruptibly(py, net, steps)
    }

    /// Spikes of recorder `rec` as numpy arrays `(ids uint32, steps uint64,
    /// payloads float64)`, in emission order.
    #[allow(clippy::type_complexity)]
    fn spikes<'py>(
        &self,
        py: Python<'py>,
        rec: usize,
    ) -> PyResult<(
        Bound<'py, PyArray1<u32>>,
        Bound<'py, PyArray1<u64>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        let r = self
            .built_ref()?
            .try_spikes(SpikeRecId(rec))
            .map_err(to_py)?;
        Ok((
            copied(&r.ids)?.into_pyarray(py),
            copied(&r.steps)?.into_pyarray(py),
            copied(&r.payloads)?.into_pyarray(py),
        ))
    }

    /// Samples of state recorder `rec`: `(steps (T,), values (T, n_neurons))`.
    #[allow(clippy::type_complexity)]
    fn state_trace<'py>(
        &self,
        py: Python<'py>,
        rec: usize,
    ) -> PyResult<(Bound<'py, PyArray1<u64>>, Bound<'py, PyArray2<f64>>)> {
        let r = self
            .built_ref()?
            .try_state_trace(StateRecId(rec))
            .map_err(to_py)?;
        let t = r.steps.len();
        let k = r.neurons.len();
        let values = ndarray::Array2::from_shape_vec((t, k), copied(&r.values)?)
            .map_err(|e| shape_error(e.to_string()))?;
        Ok((copied(&r.steps)?.into_pyarray(py), values.into_pyarray(py)))
    }

    /// Spike count of every neuron of recorder `rec`'s population in steps
    /// [from_step, to_step): the rate-coded readout.
    fn spike_counts<'py>(
        &self,
        py: Python<'py>,
        rec: usize,
        from_step: u64,
        to_step: u64,
    ) -> PyResult<Bound<'py, PyArray1<u32>>> {
        let net = self.built_ref()?;
        let n = net
            .recorded_population(SpikeRecId(rec))
            .and_then(|p| net.population(p))
            .map_err(to_py)?
            .len;
        let r = net.try_spikes(SpikeRecId(rec)).map_err(to_py)?;
        Ok(r.counts(n, from_step, to_step).into_pyarray(py))
    }

    /// Empties every recorder (the network state is kept).
    fn clear_records(&mut self) -> PyResult<()> {
        self.built()?.clear_records();
        Ok(())
    }

    /// Name, size, model, state variables and channels of population `pop`.
    fn population_info<'py>(&self, py: Python<'py>, pop: usize) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let (name, len, model, vars, chans) = match &self.inner {
            Inner::Built(n) => {
                let i = n.population(PopId(pop)).map_err(to_py)?;
                (i.name, i.len, i.model, i.state_vars, i.channels)
            }
            _ => {
                return Err(invalid_parameter(
                    "population_info needs a built network (call build or run first)",
                ))
            }
        };
        d.set_item("name", name)?;
        d.set_item("len", len)?;
        d.set_item("model", model)?;
        d.set_item("state_vars", vars.to_vec())?;
        d.set_item("channels", chans.to_vec())?;
        Ok(d)
    }

    /// The parameters population `pop` was created with, by keyword of its
    /// `add_*` method (flags as 0/1; `noise_*` after `set_noise`). Array
    /// arguments (phases, payloads, spike times) are not included.
    fn population_params<'py>(&self, py: Python<'py>, pop: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = self.params.get(pop).ok_or_else(|| {
            to_py(spikemap::Error::IndexOutOfRange(format!(
                "population {pop} (the network has {})",
                self.params.len()
            )))
        })?;
        let d = PyDict::new(py);
        for (k, v) in p {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// Number of populations.
    #[getter]
    fn population_count(&self) -> usize {
        self.params.len()
    }

    /// Number of projections (builds the network if needed).
    #[getter]
    fn projection_count(&mut self) -> PyResult<usize> {
        Ok(self.built()?.projection_count())
    }

    /// Projection `proj` read back (builds the network if needed):
    /// `{"pre", "post", "channel", "pre_idx", "post_idx", "weights",
    /// "delays"}`, one entry per synapse in the arrays (delays in steps),
    /// sorted by source with each source's delivery order kept.
    fn projection<'py>(&mut self, py: Python<'py>, proj: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = self.built()?.projection(ProjId(proj)).map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("pre", p.pre.0)?;
        d.set_item("post", p.post.0)?;
        d.set_item("channel", p.channel)?;
        d.set_item("pre_idx", p.pre_idx.into_pyarray(py))?;
        d.set_item("post_idx", p.post_idx.into_pyarray(py))?;
        d.set_item("weights", p.weights.into_pyarray(py))?;
        d.set_item("delays", p.delay_steps.into_pyarray(py))?;
        Ok(d)
    }

    /// The time step (ms).
    #[getter]
    fn dt_ms(&self) -> f64 {
        match &self.inner {
            Inner::Building(b) => b.dt_ms(),
            Inner::Built(n) => n.dt_ms(),
            Inner::Poisoned => f64::NAN,
        }
    }

    /// Steps run so far.
    #[getter]
    fn current_step(&self) -> u64 {
        match &self.inner {
            Inner::Built(n) => n.current_step(),
            _ => 0,
        }
    }

    /// Synapse visits so far (spikes x outgoing synapses delivered).
    #[getter]
    fn synaptic_events(&self) -> u64 {
        match &self.inner {
            Inner::Built(n) => n.synaptic_events(),
            _ => 0,
        }
    }

    /// Number of synapses (after build).
    #[getter]
    fn synapse_count(&self) -> PyResult<usize> {
        Ok(self.built_ref()?.synapse_count())
    }

    /// Slots of the delay rings (after build).
    #[getter]
    fn ring_slots(&self) -> PyResult<usize> {
        Ok(self.built_ref()?.ring_slots())
    }

    /// Steps per window of a windowed run, 1 when the network runs step by
    /// step (after build).
    #[getter]
    fn window_steps(&self) -> PyResult<u64> {
        Ok(self.built_ref()?.window_steps())
    }

    /// Bytes held by states, rings and synapses (after build).
    #[getter]
    fn memory_bytes(&self) -> PyResult<usize> {
        Ok(self.built_ref()?.memory_bytes())
    }

    /// True once the network has been built.
    #[getter]
    fn built_flag(&self) -> bool {
        matches!(self.inner, Inner::Built(_))
    }
}

/// A copy of a record for Python, allocated fallibly: records may hold
/// gigabytes, and a failed allocation must be Python's `MemoryError`, not
/// an abort of the process.
fn copied<T: Clone>(values: &[T]) -> PyResult<Vec<T>> {
    let mut out = Vec::new();
    out.try_reserve_exact(values.len()).map_err(|_| {
        pyo3::exceptions::PyMemoryError::new_err(format!(
            "no memory for a copy of {} recorded values ({} bytes)",
            values.len(),
            std::mem::size_of_val(values)
        ))
    })?;
    out.extend_from_slice(values);
    Ok(out)
}

/// Runs `steps` steps in slices sized to take about 0.1 s each, checking
/// for signals (KeyboardInterrupt) between slices.
fn run_interruptibly(py: Python<'_>, net: &mut RsNetwork, steps: u64) -> PyResult<()> {
    let values = net.state_values_after(steps);
    if values > spikemap::snn::MAX_RECORDED_STATE_VALUES as u128 {
        return Err(invalid_parameter(format!(
            "{steps} steps would leave {values} values in the state recorders, more than \
             MAX_RECORDED_STATE_VALUES = {}: run shorter stretches and clear_records() between \
             them, or sample fewer neurons or less often",
            spikemap::snn::MAX_RECORDED_STATE_VALUES
        )));
    }
    let mut left = steps;
    let mut slice: u64 = 64;
    // Whole windows (else whole sub-windows) of a windowed run: a window
    // cut after one or two sub-windows leaves its blocks' cells cold for
    // the next (the results are the same either way).
    let (window, sub) = (net.window_steps(), net.window_sub_steps());
    let dropped_before = net.dropped_spikes();
    while left > 0 {
        let whole = if slice >= window {
            slice / window * window
        } else if slice >= sub {
            slice / sub * sub
        } else {
            slice
        };
        let n = whole.min(left);
        let t0 = std::time::Instant::now();
        let ran = py.detach(|| net.run(n));
        left -= n;
        py.check_signals()?;
        if ran.is_err() {
            let dropped = net.dropped_spikes() - dropped_before;
            // Not silently: the run stops here, its records kept.
            return Err(invalid_parameter(format!(
                "the spike recorders are full (max_recorded_spikes): {dropped} spikes were not \
                 recorded; the run stopped at step {} with {} steps left (read the records, then \
                 clear_records() to go on)",
                net.current_step(),
                left
            )));
        }
        let took = t0.elapsed().as_secs_f64();
        // Aim each slice at ~0.25 s (within a factor of 4 per adjustment):
        // long enough for several sub-windows, short enough for Ctrl-C.
        let scale = if took > 0.0 {
            (0.25 / took).clamp(0.25, 4.0)
        } else {
            4.0
        };
        slice = ((n as f64 * scale) as u64).max(1);
    }
    Ok(())
}

impl PyNetwork {
    fn len_of(&mut self, pop: usize) -> PyResult<usize> {
        b_len(self.builder()?, pop)
    }
}

fn b_len(b: &NetworkBuilder, pop: usize) -> PyResult<usize> {
    b.population_len(PopId(pop)).map_err(to_py)
}

/// Adds the simulator classes, and the limits and defaults of
/// `Network` (defined once, in `spikemap::snn`), to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyNetwork>()?;
    m.add("MAX_DELAY_STEPS", spikemap::snn::MAX_DELAY_STEPS)?;
    m.add("MAX_RANDOM_SYNAPSES", spikemap::snn::MAX_RANDOM_SYNAPSES)?;
    m.add("MAX_RECORDED_SPIKES", spikemap::snn::MAX_RECORDED_SPIKES)?;
    m.add(
        "MAX_RECORDED_STATE_VALUES",
        spikemap::snn::MAX_RECORDED_STATE_VALUES,
    )?;
    m.add("MAX_RING_BYTES", spikemap::snn::MAX_RING_BYTES)?;
    m.add(
        "DEFAULT_PARALLEL_MIN_NEURONS",
        spikemap::snn::DEFAULT_PARALLEL_MIN_NEURONS,
    )?;
    Ok(())
}
