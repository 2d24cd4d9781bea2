# airground: `make demo` (whole pipeline on a real airport) and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
AIRPORT ?= LFPO
# Local OSM mirror: $AIRGROUND_OSM_MIRROR, else ../shared/osm when it exists, else Overpass.
MIRROR ?= $(or $(AIRGROUND_OSM_MIRROR),$(wildcard ../shared/osm))
MIRROR_OPT := $(if $(MIRROR),--mirror $(MIRROR),)
AG := $(BIN)/airground

.PHONY: install demo test lint validate configs clean-artifacts

install: $(VENV)/.installed

# torch first and explicitly (the CPU build on disk), then the project with its dev extra.
$(VENV)/.installed: pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $@

demo: install
	$(AG) fetch-osm $(AIRPORT) $(MIRROR_OPT)
	$(AG) build-graph $(AIRPORT)
	$(AG) annotate-segments

test: install
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check cli pipeline tests benchmarks

clean-artifacts:
	find artifacts -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +

configs: install
	$(BIN)/python -c "from pipeline.config import Config, to_yaml; print(to_yaml(Config()), end='')" > configs/default.yaml
