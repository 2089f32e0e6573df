"""params.yaml as one typed tree, read once per command by the CLI (docs/architecture.md).

Every section is a frozen dataclass beside the code that uses it; ``Params`` gathers them.
Defaults live only in those types; :func:`negobs.core.params.build` checks every value and
names its dotted path (``hazards.cell_m``) in the message (exit 3). Libraries never read the
file: a command loads the tree with :func:`project_params` and hands each library its typed
section (``params.hazards``, ``params.train``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from negobs.core.params import build, load_params, wants_defaults
from negobs.deploy.camera.mount import Mount
from negobs.deploy.geometry.config import GeometryParams
from negobs.deploy.geometry.hazards import HazardSection
from negobs.deploy.localize.config import LocalizeConfig
from negobs.deploy.ride.decide import RideParams
from negobs.deploy.runtime.bench import BenchParams
from negobs.labels.params import LabelsParams
from negobs.pipeline.data.ingest import IngestParams
from negobs.pipeline.data.split import SplitParams
from negobs.pipeline.data.stats import StatsParams
from negobs.pipeline.evaluation.config import EvaluateParams
from negobs.pipeline.export.config import ExportParams
from negobs.pipeline.release.config import AddParams
from negobs.pipeline.synth.depth_scenes import SceneGrid
from negobs.pipeline.synth.photos import SynthConfig
from negobs.pipeline.synth.rgbd import SceneConfig
from negobs.pipeline.synth.ride import HeldOutRides, SyntheticRide
from negobs.pipeline.training.config import TrainParams


@dataclass(frozen=True)
class LocalizeSection(LocalizeConfig):
    """``localize:``: the localisation's tunables (a :class:`LocalizeConfig`, what
    ``negobs localize`` and the ride take) and ``synth``, what `negobs synth rgbd` generates
    (a pipeline type, so the two meet here: deploy cannot import pipeline)."""

    synth: SceneConfig = field(default_factory=SceneConfig)


@dataclass(frozen=True)
class RideSection(RideParams):
    """``ride:``: the loop's settings (a :class:`RideParams`, what ``negobs ride`` takes),
    ``synth``, the synthetic ride of `negobs synth ride`, and ``evaluate``, its held-out rides
    (pipeline types, so they meet here: deploy cannot import pipeline)."""

    synth: SyntheticRide = field(default_factory=SyntheticRide)
    evaluate: HeldOutRides = field(default_factory=HeldOutRides)


@dataclass(frozen=True)
class GeometrySection(GeometryParams):
    """``geometry:``: the assessors' section (a :class:`GeometryParams`, what ``negobs
    incline`` / ``edge`` take) and ``scenes``, the grid of `negobs synth geometry` (a
    pipeline type, so the two meet here: deploy cannot import pipeline)."""

    scenes: SceneGrid = field(default_factory=SceneGrid)


@dataclass(frozen=True)
class Params:
    """The whole params.yaml: one field per section (an absent section takes its defaults)."""

    seed: int = 0
    # the pipeline's sections
    synth: SynthConfig = field(default_factory=SynthConfig)
    ingest: IngestParams = field(default_factory=IngestParams)
    labels: LabelsParams = field(default_factory=LabelsParams)
    split: SplitParams = field(default_factory=SplitParams)
    stats: StatsParams = field(default_factory=StatsParams)
    train: TrainParams = field(default_factory=TrainParams)
    evaluate: EvaluateParams = field(default_factory=EvaluateParams)
    export: ExportParams = field(default_factory=ExportParams)
    release: AddParams = field(default_factory=AddParams)
    # the chair's sections
    bench: BenchParams = field(default_factory=BenchParams)
    localize: LocalizeSection = field(default_factory=LocalizeSection)
    ride: RideSection = field(default_factory=RideSection)
    mount: Mount = field(default_factory=Mount)
    geometry: GeometrySection = field(default_factory=GeometrySection)
    hazards: HazardSection = field(default_factory=HazardSection)


def project_params(path: str | Path, *, deployed: bool = False) -> Params:
    """The params file at ``path`` as one checked tree. A missing file is an error (exit 3),
    except for a ``deployed`` command (``detect``, ``localize``, ``incline``, ``edge``,
    ``bench``) given the implicit ``params.yaml``: it runs on the chair's computer without a
    project and takes the built-in defaults (said on stderr by ``wants_defaults``)."""
    defaults = deployed and wants_defaults(path)
    return build(Params, load_params(path, defaults=defaults), "", path=path)
