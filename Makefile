ENV ?= env1
PRESET ?= default
SEEDS ?=
PY ?= python

.PHONY: install lint test train bench quickstart sweep reproduce

install:
	$(PY) -m pip install -e '.[test]'

lint:
	$(PY) -m ruff check rsprior_jax tests

test:
	$(PY) -m pytest -q -n auto --dist loadscope

# make train ENV=env3 [PRESET=tiny] [SEEDS=3]
train:
	$(PY) -m rsprior_jax train --env $(ENV) --preset $(PRESET) $(if $(SEEDS),--seeds $(SEEDS),)

quickstart:
	$(PY) -m rsprior_jax train --env $(ENV) --preset tiny --out runs/quickstart --overwrite

bench:
	$(PY) -m rsprior_jax.bench --json BENCH.json

# make sweep ENV=env1 PRESET=tiny GRID='w_causality=5,15 w_repeatability=5,15' SEEDS=3 OUT=runs/sweep
GRID ?= w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3
OUT ?=
sweep:
	$(PY) -m rsprior_jax.sweep --env $(ENV) --preset $(PRESET) --grid '$(GRID)' --seeds $(or $(SEEDS),3) --out $(or $(OUT),runs/sweep-$(ENV)-$(PRESET))

# make reproduce [PRESET=tiny] [JOBS=6] [ARGS='--seeds 2 --studies priors,transfer']
JOBS ?= 1
reproduce:
	$(PY) -m rsprior_jax.reproduce --preset $(PRESET) --jobs $(JOBS) $(ARGS)
