"""``localize:`` of params.yaml: the tunables of the localisation and its 1 m warning."""

from __future__ import annotations

from dataclasses import dataclass

from negobs.core.errors import InputError
from negobs.core.params import between
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD


@dataclass(frozen=True)
class LocalizeConfig:
    """Tunables of the localisation (``localize:`` in params.yaml; its ``synth`` belongs to
    `negobs synth rgbd`: the tree's ``LocalizeSection``, negobs.cli.params)."""

    window_px: int = between(5, lo=1)
    min_valid_px: int = between(3, lo=1)
    depth_min_m: float = between(0.1, lo=0.0)
    depth_max_m: float = between(10.0, lo=0.0)
    warn_distance_m: float = between(1.0, lo=0.0)
    margin_m: float = between(0.05, lo=0.0)
    warn_on_invalid: bool = True
    # the detector's threshold: one value for `negobs detect`, `localize` and `ride`
    conf_threshold: float = between(DEFAULT_CONF_THRESHOLD, lo=0.0, hi=1.0)
    # `negobs localize evaluate`: the depth channel's IMU reading of a synthetic scene is the
    # truth's attitude plus gaussian noise of this sigma (deg, pitch and roll each), drawn
    # from imu_noise_seed and the scene id (repeatable); scoring keeps the exact truth
    imu_noise_deg: float = between(0.5, lo=0.0, hi=10.0)
    imu_noise_seed: int = 0

    def __post_init__(self) -> None:
        if self.min_valid_px > self.window_px ** 2:
            raise InputError(f"need min_valid_px <= window_px**2 (got {self.min_valid_px} > "
                             f"{self.window_px}**2)", field="localize.min_valid_px")

    @property
    def threshold_m(self) -> float:
        """Distance at or below which a B, C or D reading triggers the warning."""
        return self.warn_distance_m + self.margin_m
