"""Real-world error profiles of the simulator: ``ideal`` (the clean physics world the physics
tests check) and ``lab`` (an uncalibrated IWR1443 on a hand-flown indoor drone, logged by a
Jetson).  Pure numpy, no ROS.

Every ``lab`` value carries its source or a one-line physical justification.  None of them is
known to the ground truth: the bag's ``/scene`` and ``/tf_static`` keep the NOMINAL mounting and
reflector position, and the frame stamps carry the logging latency, exactly as a real recording
would.  The effects act on the signal (ADC samples, scatterer geometry, frame stamps), never on
an estimate.

Randomness: per-bag draws (mount error, reflector offset, stamp latency) come from
``default_rng([seed, 77])`` and per-frame draws (chirp jitter, vibration, phase noise) from
``default_rng([seed, 3000 + k])``, separate from the ``ideal`` streams, so ``ideal`` bags are
unchanged by the profile's existence.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

REALISM_PROFILES = ("ideal", "lab")


@dataclass(frozen=True)
class Realism:
    """Parameters of the error effects (SI units, deg / dB where named).  Zero disables one."""

    name: str = "ideal"
    # --- RF front end ------------------------------------------------------------------------
    # Chirp-start jitter against the ADC: bimodal 0 / 1.1 ns (TI application note SPRACV2,
    # xWR1843/2243 chirp timing); a chirp starting late by dt shifts the beat phase by
    # -2 pi f_IF dt, so it is range dependent (0.4 deg at 1 MHz IF).
    chirp_jitter_s: float = 0.0
    chirp_jitter_probability: float = 0.5
    # LO phase noise, single-sideband dBc/Hz at 1 MHz offset with a 1/f^2 slope (xWR14xx data
    # sheets: about -95 dBc/Hz at 1 MHz).  A 1/f^2 phase noise is white FREQUENCY noise, and the
    # beat signal sees phi(t) - phi(t - tau) ~ tau * dphi/dt: range correlated, it cancels for
    # near targets and raises the skirt of strong far ones.  None disables it.
    phase_noise_dbc_hz: float | None = None
    # I/Q gain (dB) and phase (deg) imbalance of each RX mixer: 0.5 dB / 3 deg give an image
    # rejection near 28-30 dB, the order of TI's complex-baseband receivers.
    iq_gain_db: tuple[float, ...] = ()
    iq_phase_deg: tuple[float, ...] = ()
    # Uncalibrated channel errors (TI SDK ``compRangeBiasAndRxChanPhase`` exists to remove them;
    # before calibration tens of degrees are normal): per RX and per TX, in dB and deg.  The
    # virtual channel v = tx * 4 + rx gets the product.  Fixed per board (this is one board).
    rx_gain_db: tuple[float, ...] = ()
    rx_phase_deg: tuple[float, ...] = ()
    tx_gain_db: tuple[float, ...] = ()
    tx_phase_deg: tuple[float, ...] = ()
    # Range bias of the uncalibrated radar: the TX and RX feed lines and the package add an
    # electrical path (the other half of ``compRangeBiasAndRxChanPhase``), m added to every range.
    range_bias_m: float = 0.0
    # --- geometry ------------------------------------------------------------------------------
    # Hand-mounted radar bracket: yaw / pitch / roll error std (deg), drawn once per bag
    # (the radar is re-mounted between sessions); /tf_static keeps the nominal mounting.
    mount_error_deg: float = 0.0
    mount_translation_error_m: float = 0.0
    # Corner reflector: the phase centre of a trihedral is its apex, behind the aperture where
    # the MOCAP marker / origin is taken (a / sqrt(3) = 5.8 cm deep for 10 cm edges), plus a
    # placement error per bag; a crumpled-foil pyramid scatters from several facets, so its
    # return is split over ``reflector_facets`` centres spread over ``reflector_depth_m``.
    reflector_offset_m: float = 0.0
    reflector_offset_std_m: float = 0.0
    reflector_facets: int = 1
    reflector_depth_m: float = 0.0
    # Drone vibration as per-chirp displacement of the radar (m): a rotor-rate line (unbalanced
    # props, ~100 Hz; 20 m/s^2 of IMU vibration is 50 um there), a bracket mode, broadband jitter.
    vibration_rotor_m: float = 0.0
    vibration_bracket_m: float = 0.0
    vibration_bracket_hz: float = 35.0
    vibration_white_m: float = 0.0
    # --- logging (Jetson Nano at 5 Hz, stamping a frame when it arrives) ------------------------
    # stamp = true start + latency_mean + N(0, jitter) + (with probability p) an extra
    # exponential scheduling delay of scale ``stamp_spike_s``.
    stamp_latency_s: float = 0.0
    stamp_jitter_s: float = 0.0
    stamp_spike_probability: float = 0.0
    stamp_spike_s: float = 0.0
    # --- the room and the flight (wall scenario) ------------------------------------------------
    # The room's walls.  None keeps the ideal world's painted plaster (0.6 mm rms), which sits at
    # the mirror / diffuse boundary; painted block or concrete (~1 mm rms, Rayleigh factor
    # exp(-(4 pi h / lambda)^2 / 2) < 1e-3 at 3.8 mm) gives no coherent mirror return, only
    # diffuse backscatter.  (Tried for lab: the end wall then loses to clutter too often.)
    wall_material: str | None = None
    # Yaw of a hand-flown drone against the ideal perpendicular: a per-leg offset (uniform in
    # [min, max] deg with a random sign) plus slow Ornstein-Uhlenbeck wander (std deg, correlation
    # s).
    leg_yaw_offset_deg: float = 0.0
    leg_yaw_offset_min_deg: float = 0.0
    yaw_wander_deg: float = 0.0
    yaw_wander_tau_s: float = 3.0

    @property
    def is_ideal(self) -> bool:
        return self.name == "ideal"

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    def channel_gains(self, num_tx: int, num_rx: int) -> np.ndarray | None:
        """Complex gain of every virtual channel (num_tx * num_rx,), or None when calibrated."""
        if not (self.rx_gain_db or self.rx_phase_deg or self.tx_gain_db or self.tx_phase_deg):
            return None

        def pick(values, n):
            return np.resize(np.asarray(values or (0.0,), float), n)

        rx = 10 ** (pick(self.rx_gain_db, num_rx) / 20) * np.exp(
            1j * np.radians(pick(self.rx_phase_deg, num_rx))
        )
        tx = 10 ** (pick(self.tx_gain_db, num_tx) / 20) * np.exp(
            1j * np.radians(pick(self.tx_phase_deg, num_tx))
        )
        return (tx[:, None] * rx[None, :]).ravel()

    def iq_coefficients(self, num_rx: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(mu, nu) per RX of ``y = mu x + nu conj(x)`` (gain g, phase p: mu = (1 + g e^-jp) / 2,
        nu = (1 - g e^jp) / 2), or None without imbalance."""
        if not (self.iq_gain_db or self.iq_phase_deg):
            return None
        g = 10 ** (np.resize(np.asarray(self.iq_gain_db or (0.0,), float), num_rx) / 20)
        p = np.radians(np.resize(np.asarray(self.iq_phase_deg or (0.0,), float), num_rx))
        return (1 + g * np.exp(-1j * p)) / 2, (1 - g * np.exp(1j * p)) / 2

    def frequency_noise_std_rad_s(self, sample_rate_hz: float) -> float:
        """Std of the LO's instantaneous frequency error per complex sample, rad/s.

        L(f) = L0 (1 MHz / f)^2 is white frequency noise of PSD (2 pi 1 MHz)^2 L0 (rad/s)^2/Hz;
        over the complex sampling bandwidth fs its variance is that times fs."""
        if self.phase_noise_dbc_hz is None:
            return 0.0
        return 2 * math.pi * 1e6 * math.sqrt(10 ** (self.phase_noise_dbc_hz / 10) * sample_rate_hz)

    def stamp_offsets_s(self, num_frames: int, seed: int) -> np.ndarray:
        """Per-frame stamp error (stamp - true frame start), s, (num_frames,); >= 0 latency."""
        if (
            self.stamp_latency_s == 0
            and self.stamp_jitter_s == 0
            and self.stamp_spike_probability == 0
        ):
            return np.zeros(num_frames)
        rng = np.random.default_rng([seed, 78])
        jitter = rng.normal(0.0, self.stamp_jitter_s, num_frames)
        spikes = (rng.uniform(size=num_frames) < self.stamp_spike_probability) * rng.exponential(
            self.stamp_spike_s or 1e-9, num_frames
        )
        # a frame is never stamped before it was measured, nor later than half a frame period
        return np.clip(self.stamp_latency_s + jitter + spikes, 0.0, 0.09)


IDEAL = Realism()

LAB = Realism(
    name="lab",
    chirp_jitter_s=1.1e-9,
    phase_noise_dbc_hz=-95.0,
    iq_gain_db=(0.5, -0.4, 0.3, -0.6),
    iq_phase_deg=(3.0, -2.0, 4.0, 2.5),
    # tens of degrees across the array, as a board reads before calibration: mostly a ramp (feed
    # lines of graded length: -5.5 deg per element, which biases the angle by asin(ramp / pi) =
    # +0.03 rad at lambda / 2) plus a few degrees of residual per chain; a larger non-linear
    # residual makes Capon null the strong wall return against its own mismatched steering
    rx_gain_db=(0.0, -0.5, 0.3, -0.4),
    rx_phase_deg=(0.0, -1.5, -14.0, -14.5),
    tx_gain_db=(0.0, -0.3),
    tx_phase_deg=(0.0, -19.0),
    # a few cm (the range-bias term TI's calibration removes); note that it also moves the
    # drone's own propeller returns (<= 0.31 m) to ~0.35 m, past a 0.3 m near-range gate
    range_bias_m=0.04,
    mount_error_deg=2.0,
    mount_translation_error_m=0.01,
    reflector_offset_m=0.058,
    reflector_offset_std_m=0.015,
    reflector_facets=4,
    reflector_depth_m=0.06,
    vibration_rotor_m=50e-6,
    # a board on a printed bracket: 0.3 mm at a 35 Hz bracket mode is 14.5 m/s^2, under the
    # 30 m/s^2 at which PX4 flags a frame's vibration; it puts Doppler sidebands 1 bin out
    vibration_bracket_m=300e-6,
    vibration_white_m=15e-6,
    # a few to tens of ms: USB/Ethernet transfer of a 1 MiB frame plus Linux scheduling
    stamp_latency_s=0.012,
    stamp_jitter_s=0.005,
    stamp_spike_probability=0.05,
    stamp_spike_s=0.025,
    wall_material=None,
    # a hand-flown leg is held 15-35 deg off the perpendicular (the paper's cause of its wall
    # over-estimate), re-aimed at each U-turn, with a few degrees of wander on top
    leg_yaw_offset_deg=35.0,
    leg_yaw_offset_min_deg=15.0,
    yaw_wander_deg=6.0,
    yaw_wander_tau_s=2.5,
)


def realism_profile(name: str | Realism) -> Realism:
    """The named profile ("ideal" or "lab"); a :class:`Realism` passes through."""
    if isinstance(name, Realism):
        return name
    profiles = {"ideal": IDEAL, "lab": LAB}
    if name not in profiles:
        raise ValueError(
            f"unknown realism profile {name!r}; choose one of {', '.join(REALISM_PROFILES)}"
        )
    return profiles[name]


def rotation_from_euler_deg(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix of intrinsic Z-Y-X Euler angles in degrees."""
    from radar_repr_ros.sim.scene import euler_to_quat, quat_to_matrix

    r, p, y = (math.radians(a) for a in (roll, pitch, yaw))
    return quat_to_matrix(euler_to_quat(np.array(r), np.array(p), np.array(y)))


__all__ = [
    "IDEAL",
    "LAB",
    "REALISM_PROFILES",
    "Realism",
    "realism_profile",
    "rotation_from_euler_deg",
]
