# negobs: two commands. `make demo` runs the pipeline on the synthetic default data,
# `make test` runs the fast test suite. Both set up .venv first (once: re-runs skip it).
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.negobs-installed

# Quiet and offline: no update checks, analytics or telemetry from any dependency.
export NO_ALBUMENTATIONS_UPDATE := 1
export DVC_NO_ANALYTICS := 1
export ITERATIVE_DO_NOT_TRACK := 1
export YOLO_OFFLINE := True
export YOLO_AUTOINSTALL := 0
export PIP_DISABLE_PIP_VERSION_CHECK := 1
export MPLBACKEND := Agg
# dvc.yaml stages call `negobs`: use the project's own.
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: help install demo test test-slow bench bench-real bench-peer bench-coco lint

help:
	@echo "make demo   - set up .venv and run the whole pipeline (dvc repro) on synthetic data"
	@echo "make test   - set up .venv and run the fast test suite"
	@echo "make bench  - run the benchmarks (speed goals, ratios against baselines)"
	@echo "make bench-real DATASET='DIR [DIR]' - train+evaluate on real photos (test split; several: crossed)"
	@echo "make bench-peer DATASET=DIR - tinyyolo vs YOLOv8n at the same budget (test split)"
	@echo "make bench-coco [SHARED=../shared] - issue 21's COCO-start study (about 6 h)"
	@echo "make test-slow - run the slow tests"
	@echo "make lint   - ruff"

$(STAMP): pyproject.toml scripts/system-deps.sh
	@bash scripts/system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev,realsense]'
	@touch $(STAMP)

install: $(STAMP)

demo: install
	$(BIN)/dvc repro
	@$(BIN)/negobs summary

test: install
	$(BIN)/python -m pytest -q

test-slow: install
	$(BIN)/python -m pytest -q -m slow

bench: install
	@bash scripts/bench.sh

# One set: all three models of FAMILY, test split. Several sets (DATASET="a b"): tinyyolo of
# each FAMILY (comma-separated: the recipe study) on each set alone, on all, on all + SYNTH
# synthetic photos, scored on every set's test split (crossed). PREVIOUS: the .json of an
# earlier run on the same split whose other families join the table and the choice.
# WEIGHTS='fastest=PATH [fastest_xl=PATH]': the Darknet files of the darknet families
# (fastest, fastest_xl; thesis optionally); with WEIGHTS one set goes through the combos
# benchmark too (its darknet model needs them). Every choice is made on the training sets' val.
, := ,
empty :=
space := $(empty) $(empty)
# the families WEIGHTS names (WEIGHTS='fastest=a.weights fastest_xl=b.weights' -> fastest,fastest_xl)
weighted = $(subst $(space),$(,),$(strip $(foreach w,$(WEIGHTS),$(firstword $(subst =, ,$(w))))))
bench-real: install
	@test -n "$(DATASET)" || { echo "usage: make bench-real DATASET='path [path ...]' [MINUTES=8] [SYNTH=150] [FAMILY=f[,f]] [PREVIOUS=results.json] [WEIGHTS='family=path ...']"; exit 2; }
	@if [ $(words $(DATASET)) -eq 1 ] && [ -z "$(WEIGHTS)" ]; then \
	  $(BIN)/python benchmarks/bench_real_photos.py "$(DATASET)" --minutes $(or $(MINUTES),8) \
	    --family $(or $(FAMILY),cpu); \
	else \
	  $(BIN)/python benchmarks/bench_real_combos.py $(DATASET) --minutes $(or $(MINUTES),8) \
	    --family $(or $(FAMILY),$(if $(WEIGHTS),$(weighted),cpu$(,)real256$(,)real$(,)transfer)) --synthetic $(or $(SYNTH),150) \
	    $(foreach p,$(PREVIOUS),--previous $(p)) $(foreach w,$(WEIGHTS),--weights $(w)) \
	    --results eval/results/real-photos-combos.md; \
	fi

# Equal-budget peer comparison (YOLOv8n from its yaml, extra `peer`, installed here) on one
# real set's test split: tinyyolo of FAMILY and YOLOv8n, MINUTES of training each, same input.
PEER_WORK = /tmp/negobs-peer-$(notdir $(DATASET))
PEER_OUT ?= eval/results/peer-$(notdir $(DATASET)).json
PEER_STAMP := $(VENV)/.negobs-peer-installed
$(PEER_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[peer]'
	@touch $(PEER_STAMP)

bench-peer: $(PEER_STAMP)
	@test -n "$(DATASET)" || { echo "usage: make bench-peer DATASET=path [MINUTES=8] [FAMILY=cpu] [PEER_OUT=file.json]"; exit 2; }
	$(BIN)/python benchmarks/bench_real_photos.py "$(DATASET)" --models tinyyolo \
	  --family $(or $(FAMILY),cpu) --minutes $(or $(MINUTES),8) --work $(PEER_WORK) \
	  --results $(PEER_WORK)/real.md
	$(BIN)/negobs export $(PEER_WORK)/training/tinyyolo/best.pt \
	  --out $(PEER_WORK)/export/tinyyolo.onnx --root $(PEER_WORK) --test $(PEER_WORK)/data/splits/test.txt
	$(BIN)/python benchmarks/bench_peer.py --root $(PEER_WORK) --minutes $(or $(MINUTES),8) \
	  --out $(PEER_OUT)

# Issue 21's study: COCO-started Yolo-Fastest vs cpu tinyyolo vs YOLOv8n on both shared real
# sets (eval/results/coco-start-study.md).
bench-coco: $(PEER_STAMP)
	SHARED=$(or $(SHARED),../shared) PY=$(BIN)/python NEGOBS=$(BIN)/negobs \
	  bash benchmarks/coco_start_study.sh

lint: install
	$(BIN)/ruff check src tests benchmarks
