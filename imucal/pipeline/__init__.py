"""The lab workflow end to end: ``allan`` on static logs, ``align``, ``estimate``, a report.

A pipeline folder (``DIR``, by default the bundled ``sample_logs/``) holds::

    DIR/static/<unit>.(csv|csv.gz|parquet)            -> allan: OUT/noise/<unit>.yaml, .png
    DIR/multipos/<body>/<unit>.(csv|csv.gz|parquet)   -> align: OUT/calibration.yaml,
                                                         OUT/calibration/*.png
    DIR/mechanism/mechanism.yaml (+ its logs, reference) -> estimate: OUT/estimate/
    DIR/mechanism/truth.yaml (optional: true joint vectors, for the u errors)

Other files in these folders (``*.truth.yaml``, ``truth.yaml``, notes) are ignored. Each
folder is optional, but there must be something to run: ``estimate`` needs the
mechanism; it uses the noise files that ``allan`` has just written (units without one
take the mechanism's own noise defaults) and the calibration that ``align`` has just
written, in place of the files the mechanism names; without ``static/`` or
``multipos/`` the mechanism's own ``noise:`` and ``calibration:`` stay in force.

The multi-position logs of one body folder are one body of ``align``, its units in
file-stem order (the first is the reference unit m of A_mn).

Every run writes ``OUT/manifest.yaml`` (``imucal.pipeline/1``): per step the SHA-256 of
every input file and of the settings, and of every output written. A step whose inputs
and outputs are unchanged since its last successful run is skipped; ``force`` redoes
everything. A step that fails stops the pipeline: the outputs of the earlier steps are
left as written, the manifest records the failure, the report says which step failed
and why, and :class:`PipelineError` is raised. Outputs that the pipeline did not write
itself (or that changed since) are not overwritten unless ``force`` is given.

Nothing here parses command-line options; ``commands/pipeline.py`` is the thin layer.

The package's modules: :mod:`~imucal.pipeline.layout` (the folder),
:mod:`~imucal.pipeline.model` (settings, outcomes, result, error),
:mod:`~imucal.pipeline.manifest` (digests and the manifest),
:mod:`~imucal.pipeline.outputs` (where a step may write; the output folder's checks),
:mod:`~imucal.pipeline.steps` (the steps and their work) and :mod:`~imucal.pipeline.run`
(:func:`run_pipeline`). Every name is importable from ``imucal.pipeline`` as before.
"""

from __future__ import annotations

from imucal.pipeline.layout import LOG_SUFFIXES, PipelineLayout, default_sample_dir, find_layout
from imucal.pipeline.manifest import (
    MANIFEST_NAME,
    SCHEMA,
    file_digest,
    read_manifest,
    validate_manifest,
)
from imucal.pipeline.model import (
    PipelineError,
    PipelineResult,
    PipelineSettings,
    Progress,
    StepOutcome,
    StepStatus,
)
from imucal.pipeline.run import REPORT_NAME, run_pipeline
from imucal.pipeline.steps import plan_steps

__all__ = [
    "LOG_SUFFIXES",
    "MANIFEST_NAME",
    "REPORT_NAME",
    "SCHEMA",
    "PipelineError",
    "PipelineLayout",
    "PipelineResult",
    "PipelineSettings",
    "Progress",
    "StepOutcome",
    "StepStatus",
    "default_sample_dir",
    "file_digest",
    "find_layout",
    "plan_steps",
    "read_manifest",
    "run_pipeline",
    "validate_manifest",
]
