# Every tunable of the negobs pipeline, one section per stage (dvc.yaml names them).
# Change a value and `dvc repro` re-runs only the stages that depend on it.

seed: 0

synth:
  # filled in by the synthetic-photo stage

ingest:
  # filled in by the ingest stage

labels:
  # filled in by the labels stage

split:
  # filled in by the split stage

stats:
  # filled in by the stats stage

train:
  # filled in by the training stage (families `cpu` and `thesis`)

evaluate:
  # filled in by the evaluation stage

export:
  # filled in by the export stage

bench:
  # filled in by the benchmark stage

localize:
  # filled in by the localisation stage

geometry:
  # filled in by the geometry stage

release:
  # filled in by the release tooling
