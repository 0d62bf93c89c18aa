"""Primary excitation: gear-mesh forces at the model's excitation points, rig tones,
broadband noise, and the rpm profiles that drive them.

The mesh of gear g at input speed n (rpm) has GMF = n / 60 x pinion teeth; harmonic h
has force amplitude F_ref (T / T_ref)^0.8 (n / n_ref)^0.5 / h, times the gear's load
pattern over the excitation points (model file). A housing alone is excited at its
bearings, each with its share and a fixed, seeded phase (the gear train's path folded
in); a housing coupled to its gear train is excited at the engaged pair's mesh points,
+F on the pinion and -F on the wheel with one seeded phase per tone, and the coupled
modes carry the force to the housing through the bearings and the frame. The final
drive meshes at the output shaft's speed times its pinion teeth; a coupled model has no
final-drive mesh of its own, so its tones act at the engaged pair's mesh points too, as
rig tones act at their gear's (an approximation: the final drive's own path is not
modelled). Because the primary path
depends on where the mesh force acts, it changes with gear and load; the secondary path
(actuator to sensors) does not.

Tonal parts are summed as quasi-stationary phasors: y(t) = Re(sum_h A_h(t) P_h(w_h(t))
e^{j theta_h(t)}) with the exact phase theta_h = 2 pi h z (shaft revolutions), where P_h
is the coupled plant's continuous response to the bearing-force pattern (exact for
steady tones; for run-ups valid while the GMF moves slowly against the modal decay).
Broadband noise is white force at every excitation point, independent point by point
(in a coupled model each gear's pinion and wheel alike, engaged or not: noise from every
mesh and bearing, not one pair's equal and opposite force), synthesised per block in the
frequency domain through the same response.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import scipy.fft

from .drift import Drift, interpolate, tone_response
from .model import ModalModel
from .plant import ContinuousModal


@dataclass(frozen=True)
class RpmProfile:
    """Piecewise-linear input speed; equal times make a step."""

    times_s: tuple[float, ...]
    rpm: tuple[float, ...]

    @staticmethod
    def steady(rpm: float) -> RpmProfile:
        return RpmProfile((0.0, 1e9), (rpm, rpm))

    @staticmethod
    def study_runup(top_rpm: float = 5000.0) -> RpmProfile:
        """10 s to set the torque, 60 s ramp to top, 5 s hold, 15 s ramp down (90 s)."""
        return RpmProfile((0.0, 10.0, 70.0, 75.0, 90.0), (0.0, 0.0, top_rpm, top_rpm, 0.0))

    @staticmethod
    def step(before: float, after: float, at_s: float) -> RpmProfile:
        return RpmProfile((0.0, at_s, at_s, 1e9), (before, before, after, after))

    def at(self, t: np.ndarray) -> np.ndarray:
        times = np.asarray(self.times_s, dtype=float)
        rpm = np.asarray(self.rpm, dtype=float)
        # np.interp with repeated times takes the later value at the step: a clean jump.
        return np.interp(t, times, rpm)

    def revolutions(self, t: np.ndarray) -> np.ndarray:
        """Input-shaft revolutions at each t (trapezoidal, exact for piecewise-linear rpm)."""
        rps = self.at(t) / 60.0
        dt = np.diff(t, prepend=t[0])
        return np.cumsum(0.5 * (rps + np.concatenate([[rps[0]], rps[:-1]])) * dt)

    def _knots(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Breakpoint times, rpm and the revolutions turned up to each, from t = 0."""
        times = np.asarray(self.times_s, dtype=float)
        rpm = np.asarray(self.rpm, dtype=float)
        if times[0] > 0.0:
            times, rpm = np.concatenate([[0.0], times]), np.concatenate([[rpm[0]], rpm])
        turned = np.concatenate([[0.0], np.cumsum(0.5 * (rpm[1:] + rpm[:-1]) / 60.0 * np.diff(times))])
        return times, rpm, turned

    def revolutions_at(self, t: np.ndarray | float) -> np.ndarray:
        """Revolutions from t = 0, exactly (each segment's speed is linear in time)."""
        times, rpm, turned = self._knots()
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 1)
        tau = t - times[i]
        slope = np.zeros_like(tau)
        inside = i + 1 < times.size
        span = np.where(inside, times[np.minimum(i + 1, times.size - 1)] - times[i], 1.0)
        slope[inside] = ((rpm[np.minimum(i + 1, times.size - 1)] - rpm[i]) / np.where(span > 0, span, 1.0))[inside]
        return turned[i] + (rpm[i] * tau + 0.5 * slope * tau * tau) / 60.0

    def times_at_revolutions(self, revolutions: np.ndarray) -> np.ndarray:
        """The times the shaft has turned each number of revolutions (increasing; NaN for
        one it never reaches): the inverse of revolutions_at, solved per segment."""
        times, rpm, turned = self._knots()
        z = np.asarray(revolutions, dtype=float)
        out = np.full(z.shape, np.nan)
        i = np.searchsorted(turned, z, side="right") - 1
        ok = (i >= 0) & (i + 1 < times.size)
        i = np.where(ok, i, 0)
        r0 = rpm[i] / 60.0
        span = times[np.minimum(i + 1, times.size - 1)] - times[i]
        a = np.where(
            span > 0, (rpm[np.minimum(i + 1, times.size - 1)] - rpm[i]) / 60.0 / np.where(span > 0, span, 1.0), 0.0
        )
        dz = z - turned[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            # r0 tau + a tau^2 / 2 = dz, in the form that stays exact as a -> 0.
            tau = np.where(
                np.abs(a) > 1e-12, 2.0 * dz / (r0 + np.sqrt(np.maximum(r0 * r0 + 2.0 * a * dz, 0.0))), dz / r0
            )
        good = ok & np.isfinite(tau) & (tau >= 0)
        out[good] = times[i][good] + tau[good]
        return out


@dataclass(frozen=True)
class FluctuatingRpm(RpmProfile):
    """A profile with the speed fluctuation of a real drive line: rpm (1 + x(t)), x a smooth
    random process of percent_rms RMS below bandwidth_hz (16 sines of random frequency and
    phase), defined up to duration_s. The revolutions follow from its integral, so every
    consumer (the mesh tones, the tachometer edges, the CAN frames, the controller's rpm)
    sees the same shaft."""

    percent_rms: float = 0.0
    bandwidth_hz: float = 2.0
    seed: int = 3
    duration_s: float = 0.0

    @staticmethod
    def of(base: RpmProfile, percent_rms: float, bandwidth_hz: float, seed: int, duration_s: float) -> FluctuatingRpm:
        return FluctuatingRpm(base.times_s, base.rpm, percent_rms, bandwidth_hz, seed, duration_s)

    def _fluctuation(self, t: np.ndarray) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        freqs = rng.uniform(0.05 * self.bandwidth_hz, self.bandwidth_hz, 16)
        phases = rng.uniform(0.0, 2.0 * np.pi, 16)
        scale = self.percent_rms / 100.0 * np.sqrt(2.0 / 16)
        return scale * np.sin(2.0 * np.pi * freqs[None, :] * np.asarray(t, dtype=float)[:, None] + phases).sum(axis=1)

    @cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, revolutions) every millisecond over the run: the integral of the speed."""
        t = np.arange(0.0, self.duration_s + 1.0, 1e-3)
        base = RpmProfile(self.times_s, self.rpm)
        rps = base.at(t) * (1.0 + self._fluctuation(t)) / 60.0
        turned = np.concatenate([[0.0], np.cumsum(0.5 * (rps[1:] + rps[:-1]) * np.diff(t))])
        return t, turned

    def at(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return RpmProfile(self.times_s, self.rpm).at(t) * (1.0 + self._fluctuation(np.atleast_1d(t)).reshape(t.shape))

    def revolutions(self, t: np.ndarray) -> np.ndarray:
        return self.revolutions_at(t)

    def revolutions_at(self, t: np.ndarray | float) -> np.ndarray:
        grid, turned = self._grid
        return np.interp(np.atleast_1d(np.asarray(t, dtype=float)), grid, turned)

    def times_at_revolutions(self, revolutions: np.ndarray) -> np.ndarray:
        grid, turned = self._grid
        z = np.asarray(revolutions, dtype=float)
        out = np.full(z.shape, np.nan)
        rising = np.concatenate([[True], np.diff(turned) > 0])
        inside = (z >= turned[0]) & (z <= turned[-1])
        out[inside] = np.interp(z[inside], turned[rising], grid[rising])
        return out


@dataclass(frozen=True)
class GearMesh:
    gear: int = 3
    torque_nm: float = 100.0
    harmonics: tuple[int, ...] = (1, 2, 3)
    final_drive_harmonics: tuple[int, ...] = (1, 2)
    force_ref_n: float = 4.0
    torque_ref_nm: float = 100.0
    rpm_ref: float = 3000.0
    final_drive_share: float = 0.5
    # Under load the mesh force shifts between the shafts' bearings (deflection): the
    # share of the odd-numbered bearings grows and the even ones shrinks with torque.
    load_shift_per_ref: float = 0.3

    def bearing_pattern(self, load_row: np.ndarray) -> np.ndarray:
        shift = self.load_shift_per_ref * (self.torque_nm / self.torque_ref_nm - 1.0)
        sides = np.where(np.arange(load_row.size) % 2 == 0, 1.0, -1.0)
        return load_row * np.clip(1.0 + shift * sides, 0.1, None)


@dataclass(frozen=True)
class Tones:
    """Fixed-frequency excitation for rigs (the study's case: 1958, 2500, 2936, 4056 Hz)."""

    freqs_hz: tuple[float, ...] = (1958.0, 2500.0, 2936.0, 4056.0)
    force_n: tuple[float, ...] = ()  # one per tone; empty: 3 N each
    gear: int = 3  # which gear's load pattern carries the tones

    def __post_init__(self) -> None:
        if not self.force_n:
            object.__setattr__(self, "force_n", (3.0,) * len(self.freqs_hz))
        if len(self.force_n) != len(self.freqs_hz):
            raise ValueError(
                f"Tones: force_n has {len(self.force_n)} values for {len(self.freqs_hz)} tones; give one per tone"
            )


@dataclass(frozen=True)
class Broadband:
    force_n_rms: float = 0.02  # per excitation point, white up to Nyquist


@dataclass
class Excitation:
    mesh: GearMesh | None = None
    rpm: RpmProfile = field(default_factory=lambda: RpmProfile.steady(0.0))
    # (time_s, gear): the gear engaged from that time on (the mesh's gear before the first).
    gear_changes: tuple[tuple[float, int], ...] = ()
    tones: Tones | None = None
    broadband: Broadband | None = field(default_factory=Broadband)
    seed: int = 1


def excitation_phases(model: ModalModel, seed: int, count: int) -> np.ndarray:
    """(count, excitation points): a phase per bearing, or one per tone for a mesh force."""
    rng = np.random.default_rng(seed)
    n = len(model.excitation_points)
    if model.mesh_excited:
        return np.repeat(rng.uniform(0, 2 * np.pi, (count, 1)), n, axis=1)
    return rng.uniform(0, 2 * np.pi, (count, n))


def gear_at(exc: Excitation, t: np.ndarray | float) -> np.ndarray:
    """The engaged gear at each time (the mesh's, then each change from its time on)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    gear = np.full(t.shape, exc.mesh.gear if exc.mesh is not None else 0, dtype=np.int32)
    for at, g in sorted(exc.gear_changes):
        gear[t >= at] = g
    return gear


@dataclass(frozen=True)
class MeshOrder:
    """One tone of a gear's mesh: harmonic h of the engaged pair or of the final drive."""

    harmonic: int
    teeth_per_rev: float  # tooth contacts per input-shaft revolution: f = rpm / 60 x this
    share: float  # of the force of the engaged pair's 1st harmonic
    pattern: np.ndarray  # complex force per excitation point at unit amplitude (model order)

    def frequency_hz(self, rpm: np.ndarray | float) -> np.ndarray:
        return np.asarray(rpm) / 60.0 * self.teeth_per_rev

    def amplitude_n(self, mesh: GearMesh, rpm: np.ndarray | float) -> np.ndarray:
        """F_ref share (T / T_ref)^0.8 (n / n_ref)^0.5 / h, the module docstring's law."""
        scale = (mesh.torque_nm / mesh.torque_ref_nm) ** 0.8
        return mesh.force_ref_n * self.share * scale * np.sqrt(np.maximum(rpm, 0.0) / mesh.rpm_ref) / self.harmonic


def mesh_orders(model: ModalModel, mesh: GearMesh, seed: int) -> list[MeshOrder]:
    """The mesh tones of mesh.gear with their force patterns and seeded phases:
    the one force model the simulator, the virtual board and the force requirement use."""
    z = model.gears.pinion_teeth[mesh.gear - 1]
    ratio = z / model.gears.wheel_teeth[mesh.gear - 1]
    z_fd = model.gears.final_pinion_teeth
    orders = [(h, float(z * h), 1.0) for h in mesh.harmonics]
    orders += [(h, z_fd * ratio * h, mesh.final_drive_share) for h in mesh.final_drive_harmonics]
    phases = excitation_phases(model, seed, len(orders))
    load_row = model.gears.bearing_load[mesh.gear - 1]
    # The load shift is a bearing pattern's; a mesh force is one force whatever the torque.
    base = load_row.astype(complex) if model.mesh_excited else mesh.bearing_pattern(load_row)
    return [MeshOrder(h, tpr, share, base * np.exp(1j * phases[i])) for i, (h, tpr, share) in enumerate(orders)]


def tone_carriers(freqs_hz: np.ndarray, fs_hz: float, start: int, count: int, block: int = 1024) -> np.ndarray:
    """e^{j 2 pi f k / fs} for k = start .. start + count - 1, (count, tones): the phasor at
    each block's first sample times the phasors within a block, both from their exact
    phases, so nothing accumulates over a run (within a few units of rounding of
    cos and sin of the sample's phase) and the transcendental work is per block, not
    per sample."""
    w = 2.0 * np.pi * np.asarray(freqs_hz, dtype=float) / fs_hz
    firsts = start + np.arange(0, count, block, dtype=float)
    base = np.exp(1j * np.outer(firsts, w))  # (blocks, tones)
    within = np.exp(1j * np.outer(np.arange(block, dtype=float), w))  # (block, tones)
    return (base[:, None, :] * within[None, :, :]).reshape(-1, w.size)[:count]


@dataclass
class _OrderTerm:
    """One mesh order of one gear, its response on the grid over the whole run's sweep."""

    mesh: GearMesh
    order: MeshOrder
    grid: np.ndarray
    response: np.ndarray  # (G, out) or per drift level


class DisplacementSynthesis:
    """Displacement (m) at the plant's outputs from the primary forces, in consecutive
    pieces of any length: next(count) gives the following count samples, the same
    numbers one call for the whole run gives (each tone and order is computed per sample
    from its exact phase; the broadband blocks come from their generator in order).

    response must map the forces at the excitation points (in model order) to the
    outputs. output_filter (freqs (G,) -> multiplier (G, n_outputs)) turns displacement
    into what a transducer gives (an accelerometer, the MFC chain), applied exactly to
    every tone and to the noise spectrum; the same seeds give the same forces, so two
    transducers at one point see one vibration. drift: the structure's slow change (its
    tones follow it). n: the run's length, which the sweeps of the mesh orders are taken
    over."""

    def __init__(
        self,
        model: ModalModel,
        response: ContinuousModal,
        exc: Excitation,
        fs_hz: float,
        n: int,
        grid_step_hz: float = 0.25,
        output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
        drift: Drift | None = None,
    ) -> None:
        self.fs_hz = fs_hz
        self.n = n
        self.position = 0
        self.n_out = response.c.shape[0]
        self._drift = drift if drift is not None and drift.moves_modes else None
        self._orders: list[_OrderTerm] = []
        self._gears = self._rpm = self._revolutions = np.zeros(0)
        if exc.mesh is not None:
            self._mesh_terms(model, response, exc, grid_step_hz, output_filter)
        self._tones: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # f, force, grid, response (drift)
        self._steady_hz: list[float] = []
        self._steady_response = np.zeros((0, self.n_out))  # rows Re, -Im per tone, times the force
        if exc.tones is not None:
            self._tone_terms(model, response, exc.tones, exc.seed, output_filter)
        self._noise = (
            BroadbandNoise(response, exc.broadband.force_n_rms, fs_hz, exc.seed + 2, output_filter=output_filter)
            if exc.broadband is not None and exc.broadband.force_n_rms > 0
            else None
        )

    def _mesh_terms(
        self,
        model: ModalModel,
        response: ContinuousModal,
        exc: Excitation,
        grid_step_hz: float,
        output_filter: Callable[[np.ndarray], np.ndarray] | None,
    ) -> None:
        assert exc.mesh is not None
        t = np.arange(self.n) / self.fs_hz
        # The run's gears, speed and shaft revolutions, once: a piece takes its samples.
        self._gears = gear_at(exc, t)
        self._rpm = exc.rpm.at(t)
        self._revolutions = exc.rpm.revolutions(t)
        nyquist = 0.5 * self.fs_hz
        # Each gear meshes only while it is engaged; its tones keep the shaft's phase.
        for g in np.unique(self._gears):
            if not 1 <= g <= len(model.gears.pinion_teeth):
                continue  # neutral (0), or a gear the model does not have: no mesh
            mesh = replace(exc.mesh, gear=int(g))
            rpm = self._rpm[self._gears == g]
            for order in mesh_orders(model, mesh, exc.seed):
                f = order.frequency_hz(rpm)
                if float(f.min()) >= nyquist:
                    continue  # above Nyquist all the run: the sampled system never sees it
                # The response on a fine grid over the frequencies this order sweeps.
                lo, hi = float(f.min()), float(min(f.max(), nyquist))
                grid = np.arange(lo, hi + 2 * grid_step_hz, grid_step_hz)
                p = tone_response(self._drift, response, grid, order.pattern)  # (G, out) or per level
                if output_filter is not None:
                    p = p * output_filter(grid)
                self._orders.append(_OrderTerm(mesh, order, grid, p))

    def _tone_terms(
        self,
        model: ModalModel,
        response: ContinuousModal,
        tones: Tones,
        seed: int,
        output_filter: Callable[[np.ndarray], np.ndarray] | None,
    ) -> None:
        phases = excitation_phases(model, seed + 1, len(tones.freqs_hz))
        load = model.gears.bearing_load
        rows = []
        for i, (f_tone, force) in enumerate(zip(tones.freqs_hz, tones.force_n, strict=True)):
            if not 0.0 < f_tone < 0.5 * self.fs_hz:
                # Sampled, it would be another tone: an alias the gearbox does not make.
                raise ValueError(
                    f"Tones: {f_tone:g} Hz is outside 0 .. {0.5 * self.fs_hz:g} Hz (Nyquist at {self.fs_hz:g} Hz)"
                )
            pattern = load[tones.gear - 1] * np.exp(1j * phases[i])
            grid = np.array([f_tone, f_tone + 1.0])
            p = tone_response(self._drift, response, grid, pattern)
            if output_filter is not None:
                p = p * output_filter(grid)
            if self._drift is not None:  # the plant drifts: the response changes sample by sample
                self._tones.append((f_tone, force, grid, p))
                continue
            # Steady tones on a steady plant: Re(P F e^{j w t}) = cos(w t) F Re P - sin(w t) F Im P
            self._steady_hz.append(f_tone)
            rows += [force * p[0].real, -force * p[0].imag]
        if rows:
            self._steady_response = np.array(rows)

    def next(self, count: int) -> np.ndarray:
        """The next count samples, (count, n_outputs)."""
        a = self.position
        self.position += count
        t = (a + np.arange(count)) / self.fs_hz
        level = self._drift.progress(t) if self._drift is not None else None
        y = np.zeros((count, self.n_out))
        if self._orders:
            gears = self._gears[a : a + count]
            for term in self._orders:
                engaged = np.flatnonzero(gears == term.mesh.gear)
                if not engaged.size:
                    continue
                rpm, rev = self._rpm[a + engaged], self._revolutions[a + engaged]
                order = term.order
                f = order.frequency_hz(rpm)
                amp = np.where(f < 0.5 * self.fs_hz, order.amplitude_n(term.mesh, rpm), 0.0)
                theta = 2 * np.pi * order.teeth_per_rev * rev
                carrier = amp * np.exp(1j * theta)
                at = interpolate(term.response, term.grid, f, None if level is None else level[engaged])
                y[engaged] += np.real(at * carrier[:, None])
        for f_tone, force, grid, p in self._tones:
            assert level is not None
            at = interpolate(p, grid, np.full(count, f_tone), level)
            y += np.real(at * force * tone_carriers(np.array([f_tone]), self.fs_hz, a, count))
        if self._steady_hz and count > 0:
            # All steady tones in one product: carriers as (count, 2K) reals (Re, Im of
            # each tone side by side) times rows (F Re P, -F Im P).
            carriers = tone_carriers(np.array(self._steady_hz), self.fs_hz, a, count)
            y += carriers.view(float).reshape(count, -1) @ self._steady_response
        if self._noise is not None:
            y += self._noise.next(count)
        return y


class BroadbandNoise:
    """White force at every excitation point through the response, block by block in the
    frequency domain (independent blocks of `block` samples), handed out in pieces of any
    length. Blocks are drawn from the generator one after the other, so the numbers do
    not depend on how the run is cut into pieces; the deviates are the forces, one per
    excitation point, so one seed is one excitation whatever the outputs. Single
    precision from the deviates on (the volts are float32)."""

    def __init__(
        self,
        response: ContinuousModal,
        force_rms: float,
        fs_hz: float,
        seed: int,
        block: int = 1 << 14,
        output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self._rng = np.random.default_rng(seed)
        self._block = block
        freqs = np.fft.rfftfreq(block, 1.0 / fs_hz)
        h = response.frf(freqs)  # (F, out, inputs)
        # A filter per output scales its row of the response.
        gain = np.full(h.shape[:2], force_rms * np.sqrt(block / 2.0), dtype=complex)
        if output_filter is not None:
            gain *= output_filter(freqs)
        # Scaled and transposed in one pass, (F, inputs, out): a block's forces times it
        # give the spectrum as (F, out), whose inverse transform is the block in order.
        self._h_t = np.empty((h.shape[0], h.shape[2], h.shape[1]), dtype=np.complex64)
        np.multiply(np.swapaxes(h, 1, 2), gain[:, None, :], out=self._h_t, casting="same_kind")
        self._h_t[0] = 0.0  # no DC
        self._pending = np.zeros((0, h.shape[1]), dtype=np.float32)

    def _next_block(self) -> np.ndarray:
        """The next block, (block, out)."""
        n_freqs, n_inputs, _ = self._h_t.shape
        w = self._rng.standard_normal((2, n_freqs, n_inputs), dtype=np.float32)  # real parts, then imaginary
        forces = np.empty((n_freqs, 1, n_inputs), dtype=np.complex64)
        forces[:, 0].real = w[0]
        forces[:, 0].imag = w[1]
        spectrum = np.matmul(forces, self._h_t)[:, 0]  # (F, out)
        return scipy.fft.irfft(spectrum, n=self._block, axis=0)

    def next(self, count: int) -> np.ndarray:
        pieces = [self._pending]
        have = self._pending.shape[0]
        while have < count:
            pieces.append(self._next_block())
            have += self._block
        joined = np.concatenate(pieces) if len(pieces) > 1 else pieces[0]
        self._pending = joined[count:]
        return joined[:count]
