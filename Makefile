# airground: `make demo` (whole pipeline on a real airport) and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
AIRPORT ?= LFPO
# Local OSM mirror: $AIRGROUND_OSM_MIRROR, else ../shared/osm when it exists, else Overpass.
MIRROR ?= $(or $(AIRGROUND_OSM_MIRROR),$(wildcard ../shared/osm))
MIRROR_OPT := $(if $(MIRROR),--mirror $(MIRROR),)
AG := $(BIN)/airground

.PHONY: install demo test separation lint validate paper browser configs clean-artifacts

install: $(VENV)/.installed

# torch first and explicitly (the CPU build on disk), then the project with its dev and ray
# extras (the tests start a local Ray: tests/test_ray.py).
$(VENV)/.installed: pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,ray]'
	@touch $@

# The whole pipeline on one real airport; stages already up to date are skipped.
demo: install
	$(AG) fetch-osm $(AIRPORT) $(MIRROR_OPT)
	$(AG) build-graph $(AIRPORT)
	$(AG) annotate-segments
	$(AG) train configs/ppo.yaml --set 'env.airports=[$(AIRPORT)]'
	@# the policy just trained (up to date: its artifact), not whichever train artifact is
	@# newest (make paper's, when it ran in the same artifacts folder)
	@policy=$$($(AG) -q train configs/ppo.yaml --set 'env.airports=[$(AIRPORT)]' --json \
	  | $(JSON_ARTIFACT)) && \
	  echo "$(AG) validate $(AIRPORT) --policy $$policy" && \
	  $(AG) validate $(AIRPORT) --policy "$$policy" $(MIRROR_OPT) && \
	  echo "$(AG) simulate --policy $$policy --aircraft 5" && \
	  $(AG) simulate --policy "$$policy" --aircraft 5 && \
	  echo "$(AG) report --policy $$policy" && \
	  $(AG) report --policy "$$policy"
	@echo "report: $$(ls -td $${AIRGROUND_ARTIFACTS:-artifacts}/report/*/ | head -1)index.html"

test: install
	$(BIN)/python -m pytest -q -m "not long"

# The minutes-long separation checks (tests marked long): where planned aircraft wait over
# 100 seeded operational schedules at LFPO 70/h and LFPG 120/h, checked from the geometry.
separation: install
	$(BIN)/python -m pytest -q -m long

# ruff on all the code; mypy ([tool.mypy] in pyproject.toml) on the typed library and CLI.
lint: install
	$(BIN)/ruff check cli pipeline tests benchmarks
	$(BIN)/mypy cli pipeline

# CI batch validation: the policy of $(TRAIN_CONFIG) trained at $(AIRPORT) (skipped when up
# to date), then validated zero-shot on every airport of the mirror (graphs built or reused);
# one table; exit 1 naming the airport and figure when a validate.thresholds minimum is missed.
TRAIN_CONFIG ?= configs/ppo.yaml
AIRPORTS ?= $(sort $(basename $(notdir $(wildcard $(MIRROR)/*.osm))))
# The "artifact" of a command's --json output (stdout holds only the JSON object).
JSON_ARTIFACT := $(BIN)/python -c 'import json, sys; print(json.load(sys.stdin)["artifact"])'
validate: install
	@out=$$(mktemp) && trap 'rm -f $$out' EXIT && \
	  $(AG) -q fetch-osm $(AIRPORT) $(MIRROR_OPT) --json > $$out && \
	  $(AG) -q build-graph $(AIRPORT) --json > $$out && \
	  $(AG) -q annotate-segments --graph "$$($(JSON_ARTIFACT) < $$out)" --json > $$out && \
	  $(AG) -q train $(TRAIN_CONFIG) --json > $$out && \
	  policy=$$($(JSON_ARTIFACT) < $$out) && \
	  $(AG) validate --policy "$$policy" $(or $(AIRPORTS),$(AIRPORT)) $(MIRROR_OPT)

# The paper's agent (configs/paper.yaml: 5-15-5 MLP, 600 000 steps, paper mode) trained at
# $(AIRPORT), then validated on every mirror airport against the paper's figure: mean delta
# at least 98 % everywhere (exit 1 otherwise).
paper: install
	@out=$$(mktemp) && trap 'rm -f $$out' EXIT && \
	  $(AG) -q fetch-osm $(AIRPORT) $(MIRROR_OPT) --json > $$out && \
	  $(AG) -q build-graph $(AIRPORT) --json > $$out && \
	  $(AG) -q annotate-segments --graph "$$($(JSON_ARTIFACT) < $$out)" --json > $$out && \
	  $(AG) -q train configs/paper.yaml --set 'env.airports=[$(AIRPORT)]' --json > $$out && \
	  policy=$$($(JSON_ARTIFACT) < $$out) && \
	  $(AG) validate --policy "$$policy" $(or $(AIRPORTS),$(AIRPORT)) $(MIRROR_OPT) \
	    --set validate.thresholds.delta_mean=98 --set 'validate.airport_thresholds={}'

# Debian's chromium for the report's headless-browser test (.ci/run calls it).
browser:
	@command -v chromium > /dev/null || { apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

clean-artifacts:
	find artifacts -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +

configs: install
	$(BIN)/python -c "from pipeline.config import Config, to_yaml; print(to_yaml(Config()), end='')" > configs/default.yaml
