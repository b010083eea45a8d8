//! The spiking mapper's network, built once with the engine's own
//! [`NetworkBuilder`], and the host protocol that presents points to it
//! and reads the memories out.

use std::f64::consts::PI;

use super::config::SpikingVsaOgmConfig;
use crate::error::Result;
use crate::mapper::vsa_ogm::{cell_encoding_phases, TileLayout};
use crate::snn::{
    phase_to_position, quantize_significant, signed_position, Connectivity, Delays, Demodulator,
    FractionalBinder, Mode, Network, NetworkBuilder, NetworkStats, Noise, PeriodicSource, PhaseSum,
    PopId, Quadrature, RateReadout, Relay, Resonator, ResonatorParams, SpikeInput, SpikeRecId,
    Weights,
};
use crate::vsa::{half_len, half_weight, AxisPair};

/// The memory resonators fire when their amplitude exceeds this.
pub(crate) const MEMORY_THRESHOLD: f64 = 1e-9;
/// Phase lead (steps) of the point -> memory complex weight: a quarter
/// step keeps the memory's zero crossings off the step boundaries, also
/// for symmetric sums (two kicks: mean position an integer or a half).
pub(crate) const KICK_LEAD: f64 = 0.25;
/// Reference offset (steps) of the demodulators' clock: a memory spike at
/// step `s` stands for the phase `(s + 1 - KICK_LEAD) / P` (the crossing,
/// a quarter step early, is labelled by its step's start) and reaches the
/// demodulators at `s + 1`.
pub(crate) const DEMOD_OFFSET: f64 = -KICK_LEAD;

/// The source whose spikes, sent with the returned delay, arrive `p`
/// steps after `pre` fired: `pre` itself (delay `p`) for one hop, else
/// the end of a chain of `hops - 1` relay populations (`{name}_relay{h}`,
/// one relay per neuron of `pre`) joined by delays of `max_delay` steps,
/// the last hop taking the rest. The first hop is the longest, so a
/// source's jitter meets the same delay bound as without relays.
fn relay_chain(
    b: &mut NetworkBuilder,
    pre: PopId,
    n: usize,
    name: &str,
    hops: u64,
    max_delay: u64,
    p: u64,
) -> Result<(PopId, Delays)> {
    let mut src = pre;
    for h in 1..hops {
        let relay = b.add_population(&format!("{name}_relay{h}"), n, Relay::new())?;
        b.connect(
            src,
            relay,
            "in",
            Connectivity::OneToOne,
            Weights::Uniform(1.0),
            Delays::Uniform(max_delay),
        )?;
        src = relay;
    }
    Ok((src, Delays::Uniform(p - (hops - 1) * max_delay)))
}

/// Neurons of the network [`MapperNetwork::build`] makes for `config` on
/// `layout` (`None` past `u128`): with `K` bins, `G` memories, `E` encoder
/// slots (`G` times two points per cycle), `C` cells per tile and `H`
/// delay hops,
/// `2K + 2E + 3EK` (axes, points, binders, binding) `+ 3GK` (memories,
/// demodulator pairs) `+ GC` (readouts) `+ (H - 1)(2K + 2E + 3EK)`
/// (the relays of the capped one-cycle delays). Counted here, before the
/// build, so that a network too large to allocate is refused first.
pub fn neuron_count(config: &SpikingVsaOgmConfig, layout: &TileLayout) -> Option<u128> {
    let k = half_len(config.vsa.dim) as u128;
    let groups = 2 * layout.n_tiles() as u128;
    let enc = groups.checked_mul(2 * config.points_per_cycle as u128)?;
    let cells = (layout.q_x() * layout.q_y()) as u128;
    let relayed = (2 * k)
        .checked_add(2 * enc)?
        .checked_add(enc.checked_mul(3 * k)?)?;
    let relays = (config.delay_hops() as u128 - 1).checked_mul(relayed)?;
    relayed
        .checked_add(3 * groups * k)?
        .checked_add(groups * cells)?
        .checked_add(relays)
}

/// Population handles of the mapper's network.
#[derive(Debug, Clone, Copy)]
pub struct MapperPopulations {
    /// `K` periodic sources at the x axis phases (active in cycle 0 only:
    /// the binders latch their phase).
    pub axis_x: PopId,
    /// The same for y.
    pub axis_y: PopId,
    /// Host input: neuron `(g S2 + s) 2 + a` carries coordinate `a` (0 = x,
    /// 1 = y) of the point presented in slot `s` of group `g`, as a
    /// graded spike of value `x_l / l` (resp. `y_l / l`).
    pub points: PopId,
    /// Fractional binders, neuron `(g S2 + s) K + k`.
    pub frac_x: PopId,
    /// The same for y.
    pub frac_y: PopId,
    /// x-y binding (phase sum), neuron `(g S2 + s) K + k`.
    pub bind: PopId,
    /// Resonator memories, neuron `g K + k` (persistent across updates).
    pub memory: PopId,
    /// In-phase demodulators, neuron `g K + k` (one per memory).
    pub demod_i: PopId,
    /// Quadrature demodulators, neuron `g K + k`.
    pub demod_q: PopId,
    /// Rate readouts, neuron `g C + c` (`c = i q_y + j`, local cell).
    pub readout: PopId,
}

/// The network and the host's side of the protocol.
pub(crate) struct MapperNetwork {
    pub net: Network,
    pub pops: MapperPopulations,
    mem_rec: SpikeRecId,
    out_rec: SpikeRecId,
    /// Recorders of every population when rasters are kept.
    all_recs: Vec<(PopId, SpikeRecId)>,
    /// Half-spectrum weights `w_k`.
    weights: Vec<f64>,
    k: usize,
    groups: usize,
    /// Presentation slots per group: `2 points_per_cycle` (a slot is busy
    /// for two cycles).
    slots: usize,
    cells: usize,
    p: u64,
    w: u64,
    jitter: u64,
    dim: usize,
}

/// What one readout produced.
pub(crate) struct ReadoutResult {
    /// Signed spike count per readout neuron of each read group, `(group, counts)`.
    pub counts: Vec<(usize, Vec<i64>)>,
}

impl MapperNetwork {
    /// Builds the network for `layout` (the same axes as the exact mapper).
    pub fn build(
        config: &SpikingVsaOgmConfig,
        layout: &TileLayout,
        axes: &AxisPair,
        resolution_m: f64,
    ) -> Result<Self> {
        let c = config;
        let p = c.steps_per_cycle;
        let period = c.period_ms();
        let k = axes.x.len();
        let groups = 2 * layout.n_tiles();
        let slots = 2 * c.points_per_cycle;
        let (qx, qy) = (layout.q_x(), layout.q_y());
        let cells = qx * qy;
        let enc = groups * slots;
        let mut b = NetworkBuilder::new(c.dt_ms)?;
        b.seed(c.vsa.seed ^ 0x5B1C_E0F5).mode(Mode::Event);
        // The maps are computed from the memory and readout recorders, so
        // none of their spikes may be dropped: no cap. The mapper empties
        // every recorder each update and readout, so they hold one
        // update's spikes at most.
        b.max_recorded_spikes(usize::MAX);
        let wq = |w: f64| quantize_significant(w, c.weight_bits);
        let phases = |v: &[f64]| v.iter().map(|ph| ph / (2.0 * PI)).collect::<Vec<f64>>();
        let axis_x = b.add_population(
            "axis_x",
            k,
            PeriodicSource::new(period, phases(&axes.x)).active_between(0.0, period),
        )?;
        let axis_y = b.add_population(
            "axis_y",
            k,
            PeriodicSource::new(period, phases(&axes.y)).active_between(0.0, period),
        )?;
        let points = b.add_population("points", enc * 2, SpikeInput)?;
        let frac_x = b.add_population("frac_x", enc * k, FractionalBinder::new(period))?;
        let frac_y = b.add_population("frac_y", enc * k, FractionalBinder::new(period))?;
        let bind = b.add_population("bind", enc * k, PhaseSum::new(period))?;
        let memory = b.add_population(
            "memory",
            groups * k,
            Resonator::new(ResonatorParams {
                freq_hz: 1000.0 / period,
                tau_ms: f64::INFINITY,
                v_th: MEMORY_THRESHOLD,
            }),
        )?;
        let demod_i = b.add_population(
            "demod_i",
            groups * k,
            Demodulator::new(period, DEMOD_OFFSET, Quadrature::InPhase),
        )?;
        let demod_q = b.add_population(
            "demod_q",
            groups * k,
            Demodulator::new(period, DEMOD_OFFSET, Quadrature::Quadrature),
        )?;
        let readout = b.add_population("readout", groups * cells, RateReadout::new())?;
        // The memories stay silent until a readout opens their gate.
        b.set_state(memory, "gate", &vec![0.0; groups * k])?;
        // Axis k -> binder k of every slot: the binders latch the phase.
        // Every one-cycle delay leaves its source through a relay chain
        // when delays are capped (none without a cap).
        let one = Weights::Uniform(1.0);
        let via = |b: &mut NetworkBuilder, pre: PopId, n: usize, name: &str| {
            relay_chain(b, pre, n, name, c.delay_hops(), c.max_delay_steps, p)
        };
        let fan = Connectivity::Pairs {
            pre: (0..enc).flat_map(|_| 0..k as u32).collect(),
            post: (0..(enc * k) as u32).collect(),
        };
        let (src, d) = via(&mut b, axis_x, k, "axis_x")?;
        b.connect(src, frac_x, "axis", fan.clone(), one.clone(), d)?;
        let (src, d) = via(&mut b, axis_y, k, "axis_y")?;
        b.connect(src, frac_y, "axis", fan, one.clone(), d)?;
        // Point coordinate -> the K binders of its slot and axis.
        let (points_out, d) = via(&mut b, points, enc * 2, "points")?;
        for (a, target) in [(0u32, frac_x), (1u32, frac_y)] {
            let conn = Connectivity::Pairs {
                pre: (0..enc as u32)
                    .flat_map(|e| std::iter::repeat_n(2 * e + a, k))
                    .collect(),
                post: (0..(enc * k) as u32).collect(),
            };
            b.connect(points_out, target, "alpha", conn, one.clone(), d.clone())?;
        }
        for (frac, channel, name) in [(frac_x, "a", "frac_x"), (frac_y, "b", "frac_y")] {
            let (src, d) = via(&mut b, frac, enc * k, name)?;
            b.connect(src, bind, channel, Connectivity::OneToOne, one.clone(), d)?;
        }
        // Binding (g, s, k) -> memory (g, k), complex weight e^{i pi / 2P}.
        let to_memory = Connectivity::Pairs {
            pre: (0..(enc * k) as u32).collect(),
            post: (0..enc)
                .flat_map(|e| {
                    let g = (e / slots) as u32;
                    (0..k as u32).map(move |kk| g * k as u32 + kk)
                })
                .collect(),
        };
        let lead = KICK_LEAD * 2.0 * PI / p as f64;
        let (cr, ci) = (wq(lead.cos()), wq(lead.sin()));
        let (bind_out, d) = via(&mut b, bind, enc * k, "bind")?;
        b.connect(
            bind_out,
            memory,
            "re",
            to_memory.clone(),
            Weights::Uniform(cr),
            d.clone(),
        )?;
        b.connect(bind_out, memory, "im", to_memory, Weights::Uniform(ci), d)?;
        // Memory (g, k) -> its demodulator pair (delay 1); pair (g, k) ->
        // readout (g, c) through weights w_k / D (cos psi, sin psi) of the
        // cell phase psi_k(c), one block shared by every group:
        // I cos psi + Q sin psi = Re M_k e^{-i psi}. The cell phases use
        // the axis phases the binders latched (rounded to positions,
        // signed), so that encoder and readout agree.
        for demod in [demod_i, demod_q] {
            b.connect(
                memory,
                demod,
                "in",
                Connectivity::OneToOne,
                one.clone(),
                Delays::Uniform(1),
            )?;
        }
        let latched = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .map(|ph| {
                    let pos = phase_to_position(ph / (2.0 * PI), p);
                    2.0 * PI * signed_position(pos, p) as f64 / p as f64
                })
                .collect()
        };
        let (lx, ly) = (latched(&axes.x), latched(&axes.y));
        let px = cell_encoding_phases(&lx, qx, resolution_m, c.vsa.length_scale_m);
        let py = cell_encoding_phases(&ly, qy, resolution_m, c.vsa.length_scale_m);
        let weights: Vec<f64> = (0..k).map(|kk| half_weight(c.vsa.dim, kk)).collect();
        let mut w_cos = Vec::with_capacity(k * cells);
        let mut w_sin = Vec::with_capacity(k * cells);
        for kk in 0..k {
            let wk = weights[kk] / c.vsa.dim as f64;
            for i in 0..qx {
                for j in 0..qy {
                    let psi = px[[i, kk]] + py[[j, kk]];
                    w_cos.push(wq(wk * psi.cos()));
                    w_sin.push(wq(wk * psi.sin()));
                }
            }
        }
        for (demod, w) in [(demod_i, w_cos), (demod_q, w_sin)] {
            b.connect(
                demod,
                readout,
                "in",
                Connectivity::BlockDiagonal { blocks: groups },
                Weights::PerSynapse(w),
                Delays::Uniform(1),
            )?;
        }
        let noise = Noise {
            jitter_ms: c.jitter_ms,
            drop_prob: c.drop_prob,
            payload_bits: c.payload_bits,
        };
        b.set_noise(bind, noise)?;
        b.set_noise(memory, noise)?;
        // Graded payloads carry `payload_bits` wherever they travel.
        let payload_only = Noise {
            payload_bits: c.payload_bits,
            ..Noise::default()
        };
        for pop in [points, demod_i, demod_q] {
            b.set_noise(pop, payload_only)?;
        }
        let mem_rec = b.record_spikes(memory)?;
        let out_rec = b.record_spikes(readout)?;
        let pops = MapperPopulations {
            axis_x,
            axis_y,
            points,
            frac_x,
            frac_y,
            bind,
            memory,
            demod_i,
            demod_q,
            readout,
        };
        let all_recs = if c.record_spikes {
            [
                axis_x, axis_y, points, frac_x, frac_y, bind, demod_i, demod_q,
            ]
            .iter()
            .map(|&q| Ok((q, b.record_spikes(q)?)))
            .collect::<Result<Vec<_>>>()?
        } else {
            Vec::new()
        };
        let mut net = b.build()?;
        // Cycle 0: the axis spikes reach the binders (delay P) by step 2P.
        net.run(2 * p)?;
        Ok(MapperNetwork {
            net,
            pops,
            mem_rec,
            out_rec,
            all_recs,
            weights,
            k,
            groups,
            slots,
            cells,
            p,
            w: c.readout_cycles,
            jitter: c.jitter_steps(),
            dim: c.vsa.dim,
        })
    }

    /// Steps to the next cycle boundary.
    fn align(&mut self) -> Result<()> {
        let r = self.net.current_step() % self.p;
        if r != 0 {
            self.net.run(self.p - r)?;
        }
        Ok(())
    }

    /// Presents the points `(group, x_l / l, y_l / l)` (in order) and runs
    /// until every binding spike has reached its memory. Each group's
    /// encoder takes `points_per_cycle` points a cycle; groups run in
    /// parallel. Returns the biological time (steps).
    pub fn present(&mut self, points: &[(usize, f64, f64)]) -> Result<u64> {
        self.align()?;
        let t0 = self.net.current_step();
        let per_cycle = self.slots / 2;
        let mut seen = vec![0usize; self.groups];
        let mut last_cycle = 0u64;
        let mut spikes = Vec::with_capacity(2 * points.len());
        for &(g, ax, ay) in points {
            let i = seen[g];
            seen[g] += 1;
            let cycle = (i / per_cycle) as u64;
            let slot = (cycle % 2) as usize * per_cycle + i % per_cycle;
            let e = (g * self.slots + slot) as u32;
            let step = t0 + cycle * self.p;
            spikes.push((2 * e, step, ax));
            spikes.push((2 * e + 1, step, ay));
            last_cycle = last_cycle.max(cycle);
        }
        self.net.inject(self.pops.points, &spikes)?;
        // Input at t_c; binders fire by t_c + 2P - 1; binding inputs by
        // + 3P - 1, binding by + 4P - 2, memory kicks by + 5P - 2 + jitter.
        let end = t0 + (last_cycle + 5) * self.p + self.jitter;
        self.net.run(end - t0)?;
        self.align()?;
        Ok(self.net.current_step() - t0)
    }

    /// Reads out `groups`: opens their memories' gates for `W` cycles (the
    /// memory spikes pass the noise afresh each cycle), lets the
    /// demodulators integrate the `W` relays and fire their sums once, sets
    /// the readout gains from the first cycle's memory spike payloads
    /// (divisive normalisation, on the host) and counts the readout spikes
    /// over `W P` steps after the sums have arrived. Returns the counts and
    /// the biological time (steps).
    pub fn read(&mut self, groups: &[usize]) -> Result<(ReadoutResult, u64)> {
        self.align()?;
        let (k, c, p, w) = (self.k, self.cells, self.p, self.w);
        let r0 = self.net.current_step();
        // The last relayed memory spike (step < r0 + W P + jitter) reaches
        // the demodulators by `fire`; their sums reach the readout at `s0`.
        let fire = r0 + w * p + self.jitter + 1;
        let s0 = fire + 1;
        let pops = self.pops;
        self.net.clear_spikes(self.mem_rec)?;
        self.net.clear_spikes(self.out_rec)?;
        let ones = vec![1.0; k];
        let zeros_k = vec![0.0; k];
        let fire_k = vec![fire as f64; k];
        for &g in groups {
            self.net
                .set_state_range(pops.memory, "gate", g * k, &ones)?;
            for demod in [pops.demod_i, pops.demod_q] {
                self.net.set_state_range(demod, "acc", g * k, &zeros_k)?;
                self.net.set_state_range(demod, "fire_at", g * k, &fire_k)?;
            }
            for (var, value) in [
                ("u", 0.0),
                ("gain", 0.0),
                ("v", 0.0),
                ("anchor", r0 as f64),
                ("win_start", s0 as f64),
                ("win_end", (s0 + w * p) as f64),
            ] {
                self.net
                    .set_state_range(pops.readout, var, g * c, &vec![value; c])?;
            }
        }
        self.net.run(p)?;
        // ||M||^2 = sum_k w_k m_k^2 / D from the first cycle's payloads.
        let mut norm2 = vec![0.0; self.groups];
        {
            let rec = self.net.spikes(self.mem_rec);
            for (&i, &m) in rec.ids.iter().zip(&rec.payloads) {
                let (g, kk) = (i as usize / k, i as usize % k);
                norm2[g] += self.weights[kk] * m * m;
            }
        }
        for &g in groups {
            let norm = (norm2[g] / self.dim as f64).sqrt();
            let gain = if norm > 0.0 && norm.is_finite() {
                1.0 / (w as f64 * norm)
            } else {
                0.0
            };
            self.net
                .set_state_range(pops.readout, "gain", g * c, &vec![gain; c])?;
        }
        self.net.run((w - 1) * p)?;
        for &g in groups {
            self.net
                .set_state_range(pops.memory, "gate", g * k, &zeros_k)?;
        }
        let end = s0 + w * p;
        let now = self.net.current_step();
        self.net.run(end - now)?;
        let mut counts: Vec<Vec<i64>> = vec![Vec::new(); self.groups];
        for &g in groups {
            counts[g] = vec![0; c];
        }
        let rec = self.net.spikes(self.out_rec);
        for (&i, &s) in rec.ids.iter().zip(&rec.payloads) {
            let (g, cc) = (i as usize / c, i as usize % c);
            if let Some(v) = counts[g].get_mut(cc) {
                *v += s as i64;
            }
        }
        let out = groups
            .iter()
            .map(|&g| (g, std::mem::take(&mut counts[g])))
            .collect();
        self.align()?;
        let elapsed = self.net.current_step() - r0;
        Ok((ReadoutResult { counts: out }, elapsed))
    }

    /// The memory resonators' states `(re, im)`, `G K` each, at the
    /// current step (a cycle boundary: the clock frame).
    pub fn memory_state(&self) -> Result<(Vec<f64>, Vec<f64>)> {
        Ok((
            self.net.state(self.pops.memory, "re")?,
            self.net.state(self.pops.memory, "im")?,
        ))
    }

    /// Overwrites the memory states (for loading a saved map).
    pub fn set_memory_state(&mut self, re: &[f64], im: &[f64]) -> Result<()> {
        self.align()?;
        self.net.set_state(self.pops.memory, "re", re)?;
        self.net.set_state(self.pops.memory, "im", im)
    }

    /// Recorded spikes since the last call, `(population name, record)`,
    /// with the memory and readout records; empties the recorders.
    pub fn take_records(&mut self) -> Vec<(String, crate::snn::SpikeRecord)> {
        let mut out = Vec::new();
        let recs: Vec<(PopId, SpikeRecId)> = self
            .all_recs
            .iter()
            .copied()
            .chain([
                (self.pops.memory, self.mem_rec),
                (self.pops.readout, self.out_rec),
            ])
            .collect();
        for (pop, rec) in recs {
            let name = self.net.population(pop).map(|i| i.name).unwrap_or_default();
            out.push((name, self.net.spikes(rec).clone()));
            let _ = self.net.clear_spikes(rec);
        }
        out
    }

    /// Engine counters since the last reset.
    pub fn stats(&self) -> &NetworkStats {
        self.net.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::GridSpec;
    use crate::mapper::spiking::{SpikingVsaOgm, MAX_NEURONS};
    use crate::mapper::vsa_ogm::VsaOgmConfig;
    use crate::snn::PopId;

    #[test]
    fn the_neuron_count_is_the_built_networks() {
        // The count that bounds the network before it is built includes the
        // demodulators and every relay (8x the rest at a short delay limit).
        let spec = GridSpec::new([0.0, 16.0, 0.0, 16.0], 1.0).unwrap();
        for (dim, tiles, points, p, max_delay) in [
            (32, 2, 1, 32, 0),
            (32, 2, 1, 32, 4),
            (64, 1, 3, 16, 5),
            (16, 4, 2, 64, 64),
        ] {
            let config = SpikingVsaOgmConfig {
                steps_per_cycle: p,
                points_per_cycle: points,
                max_delay_steps: max_delay,
                ..SpikingVsaOgmConfig::from_exact(VsaOgmConfig {
                    dim,
                    tiles,
                    length_scale_m: 2.0,
                    ..VsaOgmConfig::default()
                })
            };
            let m = SpikingVsaOgm::new(spec, config).unwrap();
            let net = m.network();
            let built: usize = (0..net.population_count())
                .map(|i| net.population(PopId(i)).unwrap().len)
                .sum();
            assert_eq!(Some(built as u128), neuron_count(&config, m.layout()));
        }
        // 154 M neurons with the relays of an 8-step delay limit (19 M
        // without demodulators and relays): refused before anything is made.
        let big = SpikingVsaOgmConfig {
            steps_per_cycle: 64,
            points_per_cycle: 64,
            max_delay_steps: 8,
            ..SpikingVsaOgmConfig::from_exact(VsaOgmConfig {
                dim: 50_000,
                tiles: 1,
                length_scale_m: 2.0,
                ..VsaOgmConfig::default()
            })
        };
        let spec = GridSpec::new([0.0, 4.0, 0.0, 4.0], 1.0).unwrap();
        let err = SpikingVsaOgm::new(spec, big).unwrap_err();
        assert!(err.to_string().contains(&MAX_NEURONS.to_string()), "{err}");
    }
}
