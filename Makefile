ENV ?= env1
PRESET ?= default
SEEDS ?=
PY ?= python

.PHONY: install test train bench quickstart

install:
	$(PY) -m pip install -e '.[test]'

test:
	$(PY) -m pytest -q

# make train ENV=env3 [PRESET=tiny] [SEEDS=3]
train:
	$(PY) -m rsprior_jax train --env $(ENV) --preset $(PRESET) $(if $(SEEDS),--seeds $(SEEDS),)

quickstart:
	$(PY) -m rsprior_jax train --env $(ENV) --preset tiny --out runs/quickstart --overwrite

bench:
	$(PY) -m rsprior_jax.bench --json BENCH.json
