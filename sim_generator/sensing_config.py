"""The configuration of the simulated world's sensing (`configs/sim.yaml` keys `sensor` and
`tracker`, part of `sim_generator.config.SimConfig`): the wrist FT sensor's model and
the person tracker's.
"""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from handover_core.config import StrictModel


class SensorConfig(StrictModel):
    """The wrist FT sensor: first-order bandwidth, coloured noise, bias, drift, repeats.

    Defaults measured on still segments of the published recordings by
    `scripts/sim_sensor_vs_real.py` (the first 0.8 s of every fifth handover, linear
    trend removed): per-channel standard deviation and lag-1/lag-2 autocorrelation of
    the noise, the fraction of readings that repeat the previous one exactly (a transport
    artefact of the 500 Hz stream), and the spread of the slow drift (slope over the
    first 3 s of each recording). The noise's lag-1 autocorrelation is that of white noise through
    the sensor's own low-pass, exp(-2π f_bw / 500): ρ ≈ 0.26-0.44 on the forces gives
    f_bw ≈ 65-105 Hz, so the signal gets an 80 Hz first-order low-pass. The torque
    channels act about the episode's torque point, where the recordings' torques are
    referred (`sim_generator.sensor`).
    """

    # Noise = a fast AR(1) plus a slow AR(1) (coefficient 0.95, about 4 Hz), fitted to
    # the measured standard deviation and lag-1/lag-2 autocorrelations (corrected for
    # the repeats); fz and tz carry most of the slow part.
    noise_std: tuple[float, float, float, float, float, float] = (
        0.1116,
        0.1141,
        0.0760,
        0.00413,
        0.0042,
        0.00203,
    )
    noise_ar1: tuple[float, float, float, float, float, float] = (
        0.249,
        0.140,
        0.107,
        0.398,
        0.391,
        0.082,
    )
    noise_slow_std: tuple[float, float, float, float, float, float] = (
        0.0065,
        0.0383,
        0.0563,
        0.00152,
        0.0,
        0.00193,
    )
    noise_slow_ar1: float = Field(0.95, ge=0, lt=1)
    repeat_probability: float = Field(0.05, ge=0, lt=1, description="reading = previous one")
    bandwidth_hz: float = Field(80.0, gt=0, description="first-order low-pass of the signal")
    tare: bool = Field(True, description="zero the sensor at the first reading (zero_ftsensor)")
    # Imperfect zeroing: the recordings start a few newtons off zero.
    bias_std: tuple[float, float, float, float, float, float] = (
        0.5,
        0.5,
        1.5,
        0.05,
        0.05,
        0.1,
    )
    drift_rate_std_per_s: tuple[float, float, float, float, float, float] = (
        0.09,
        0.09,
        0.16,
        0.009,
        0.012,
        0.04,
    )
    # Small: more would add power below 10 Hz that the still segments do not show.
    random_walk_std_per_sqrt_s: tuple[float, float, float, float, float, float] = (
        0.02,
        0.02,
        0.02,
        0.0003,
        0.0003,
        0.0003,
    )

    @field_validator("noise_ar1")
    @classmethod
    def _ar1(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not all(0 <= a < 1 for a in v):
            raise ValueError("noise_ar1 values must be in [0, 1)")
        return v

    @field_validator(
        "noise_std",
        "noise_slow_std",
        "bias_std",
        "drift_rate_std_per_s",
        "random_walk_std_per_sqrt_s",
    )
    @classmethod
    def _non_negative(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(x < 0 for x in v):
            raise ValueError("standard deviations must be >= 0")
        return v


class TrackerConfig(StrictModel):
    """The person tracker between the closed loop's cell and its controller
    (`sim_generator.tracker.TrackerModel`): what the controller gets of the person's
    points (hand, wrist, elbow, shoulder, head, chest, pelvis). The ISO monitor keeps
    judging the true ones. The episode generator does not use it.

    Defaults: a marker-based motion-capture system of the OptiTrack PrimeX / Qualisys
    class, the tracker of a collaborative cell that must see a person's hand at the
    controller's pace. A markerless skeleton tracker of the Azure Kinect DK class
    (Microsoft's Body Tracking SDK) is the other common case: 30 Hz (the DK's depth
    modes, learn.microsoft.com/azure/kinect-dk/hardware-specification), about 90 ms
    from capture to frame (Microsoft publishes none; Azure-Kinect-Sensor-SDK issue #816,
    the tracker handing out the third most recent frame), a few millimetres of noise
    (below the camera's per-pixel depth noise, sigma <= 17 mm: Tölgyessy et al., Sensors
    21(2):413, 2021), a few % of frames lost in runs of a few (issue #897; 10 % under IR
    interference, imec, DSP 2025): `rate_hz: 30, latency_s: 0.09, noise_m: 0.005,
    dropout_probability: 0.03, dropout_burst_frames: 3`, with the controller's
    `sequence.tracking_max_age_s` raised above a frame's age (docs/safety.md).
    """

    enabled: bool = Field(
        True,
        description=(
            "the controller gets the tracker's frames; false: the true points at every "
            "tick, stamped with the tick's time"
        ),
    )
    rate_hz: float = Field(
        120.0,
        gt=0,
        description=(
            "frames per second (motion capture runs at 100-240 Hz and more: OptiTrack "
            "PrimeX 41 at up to 180 Hz with its 5.56 ms camera latency, Motive 3.0 docs)"
        ),
    )
    latency_s: float = Field(
        0.008,
        ge=0,
        description=(
            "capture to delivery: a PrimeX 41's 5.56 ms camera latency (OptiTrack docs, "
            "Latency Measurements) plus the solve and the network; measured end to end "
            "on Qualisys systems: under 6 ms at 160 Hz, 6-7 ms at 200 Hz (Qualisys "
            "real-time tests, ETH Zurich)"
        ),
    )
    # Markers are located to well under a millimetre (OptiTrack PrimeX 22: ±0.12 to
    # ±0.74 mm, Krumpek et al., arXiv 2502.21189); the points the controller uses are
    # joint centres and a palm point estimated from skin markers, which move over the
    # bones: a few millimetres.
    noise_m: float = Field(
        0.002,
        ge=0,
        description="standard deviation per axis of each point, per frame (m)",
    )
    # Frames lose the hand when its markers are occluded (the arm turning, the object
    # in the way): not a published rate; 1 % of frames, in runs of 5 frames (42 ms).
    dropout_probability: float = Field(
        0.01,
        ge=0,
        lt=1,
        description="fraction of frames lost (marker occlusion; an estimate)",
    )
    dropout_burst_frames: float | None = Field(
        5.0,
        ge=1,
        description=(
            "mean length of a run of lost frames (Gilbert's two-state chain); None: each "
            "frame lost independently"
        ),
    )

    @model_validator(mode="after")
    def _burst(self) -> TrackerConfig:
        # Gilbert's chain needs P(lost | delivered) = p / ((1 - p) L) <= 1.
        p, burst = self.dropout_probability, self.dropout_burst_frames
        if burst is not None and p > 0 and p / ((1 - p) * burst) > 1:
            raise ValueError(
                f"dropout_probability {p} cannot be reached with bursts of {burst} frames "
                "(lengthen the bursts)"
            )
        return self
