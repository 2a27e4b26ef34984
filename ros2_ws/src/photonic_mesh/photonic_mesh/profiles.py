"""Named noise profiles: one committed table of chip parameters, each with its source.

``paper`` follows the paper's board and detectors; where the paper gives no
number the value is chosen once here, with the reason beside it, and fitted
at most to the single-loop figures (11.4 / 13.7 bits). ``ideal`` keeps the
unknown heater offsets (a property of every real chip) but has perfect
sensors, couplers and converters.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class NoiseProfile:
    """Parameters of a simulated chip. SI units throughout."""

    name: str
    # Light and detectors.
    optical_power_w: float
    responsivity_a_per_w: float
    responsivity_spread: float
    dark_current_a: float
    dark_current_spread: float
    read_noise_a: float
    shot_noise: bool
    adc_bits: int | None
    adc_headroom: float
    # Heaters.
    dac_bits: int | None
    heater_v_max: float
    heater_resistance_ohm: float
    heater_resistance_spread: float
    power_per_2pi_w: float
    efficiency_spread: float
    crosstalk_nearest: float
    crosstalk_decay: float
    drift_rad_per_sqrt_s: float
    # Passive optics.
    coupler_error_rad: float
    # Coherent receivers and input modulators.
    receiver_tap: float
    receiver_responsivity_a_per_w: float
    receiver_phase_offset: bool
    receiver_imbalance: float
    modulator_bits: int | None

    @property
    def heater_p_max_w(self) -> float:
        """Largest heater power the DAC range allows with the nominal resistance."""
        return self.heater_v_max ** 2 / self.heater_resistance_ohm

    def with_changes(self, **changes: object) -> 'NoiseProfile':
        """Return a copy with some parameters changed (names are checked)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f'unknown profile parameters {unknown}; allowed: {sorted(known)}')
        return replace(self, **changes)  # type: ignore[arg-type]


PAPER = NoiseProfile(
    name='paper',
    # Chosen: -3 dBm per input waveguide (the paper chip has one input, an
    # N x N chip N of them), inside the detectors' linear range 0..-40 dBm
    # (Fig. 3b). A mesh divides its light, so the total grows with N.
    optical_power_w=0.5e-3,
    # Paper Sec. 2.2 / Fig. 3b: 18 nA/mW.
    responsivity_a_per_w=18e-9 / 1e-3,
    # Chosen: Fig. 3b shows several detectors on one curve; 0.2 % rms spread.
    responsivity_spread=0.002,
    # Paper Sec. 2.2: about 30 pA, measured and subtracted; chosen 20 % spread.
    dark_current_a=30e-12,
    dark_current_spread=0.2,
    # Chosen: front-end input-referred noise per sample, set so the single
    # psi loop's precision is near the paper's 13.7 bits.
    read_noise_a=0.5e-12,
    shot_noise=True,
    # Paper Suppl. 2: 18-bit ADCs. Chosen: the front-end gain puts full scale
    # 10 % above the current of all the chip's light on one detector (10 nA
    # for the paper chip), so no reading clips.
    adc_bits=18,
    adc_headroom=1.1,
    # Paper Suppl. 2: 16-bit DACs. Chosen 0..10 V into 500 ohm: 200 mW,
    # four periods, wide enough for Fig. 7's 64 mW working point and jumps.
    dac_bits=16,
    heater_v_max=10.0,
    heater_resistance_ohm=500.0,
    heater_resistance_spread=0.05,
    # Paper Sec. 4.2: 0..50 mW is about 2 pi; chosen 5 % spread between heaters.
    power_per_2pi_w=50e-3,
    efficiency_spread=0.05,
    # Chosen: 2 % of a neighbouring heater's power reaches a waveguide one
    # pitch away, decaying by e per further pitch (trench-isolated Si heaters).
    crosstalk_nearest=0.02,
    crosstalk_decay=1.0,
    # Chosen: 1 mrad/sqrt(s) random walk per heater: an unlocked PR wanders by
    # about 1.5 % in 16 min, as the unlocked stretch of Fig. 6c does.
    drift_rad_per_sqrt_s=1e-3,
    # Chosen: 10 mrad rms coupler angle error, i.e. splitting 50 +- 1 %.
    coupler_error_rad=0.01,
    # Chosen: receivers tap 1 % into germanium diodes of 1 A/W, with an unknown
    # hybrid phase offset (Suppl. 1 calibrates it) and 2 % arm imbalance.
    receiver_tap=0.01,
    receiver_responsivity_a_per_w=1.0,
    receiver_phase_offset=True,
    receiver_imbalance=0.02,
    # Chosen: 12-bit amplitude and phase for the N x N chips' E/O modulators.
    modulator_bits=12,
)

IDEAL = PAPER.with_changes(
    name='ideal', responsivity_spread=0.0, dark_current_a=0.0, dark_current_spread=0.0,
    read_noise_a=0.0, shot_noise=False, adc_bits=None, dac_bits=None,
    heater_resistance_spread=0.0, efficiency_spread=0.0, crosstalk_nearest=0.0,
    drift_rad_per_sqrt_s=0.0, coupler_error_rad=0.0, receiver_phase_offset=False,
    receiver_imbalance=0.0, modulator_bits=None)

PROFILES: dict[str, NoiseProfile] = {p.name: p for p in (IDEAL, PAPER)}


def get_profile(name: str) -> NoiseProfile:
    """Return the profile called ``name``; ``ValueError`` naming the allowed ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f'unknown noise profile {name!r}: allowed are '
                         f'{", ".join(sorted(PROFILES))}') from None
