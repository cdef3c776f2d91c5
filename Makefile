# Two commands do all the set-up on a fresh machine, in either order:
#   make demo   -- the main job (ompl-handnet demo on the shipped model)
#   make test   -- the test suite
# Each creates .venv and installs the package into it when it is missing or stale.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test demo bench clean weights

$(STAMP): setup.cfg pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,ray]'
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/ompl-handnet demo

bench: $(STAMP)
	$(PY) benchmarks/groundtruth_speed.py

clean:
	rm -rf $(VENV) build *.egg-info demo_out sim_out

# Reproduce the shipped weights (about 85 min on 2 cores, the sum of the steps timed in docs/models.md;
# data goes to the cache folder).
# The datasets on a Ray cluster: make weights BACKEND=ray [ADDRESS=host:6379] (docs/scale.md)
OH := $(VENV)/bin/ompl-handnet
BACKEND ?= local
ADDRESS ?=
ON := --backend $(BACKEND) $(if $(ADDRESS),--address $(ADDRESS))
weights: $(STAMP)
	$(OH) dataset self --n 2000000 --seed 0 $(ON)
	$(OH) dataset self --n 200000 --seed 1 $(ON)
	$(OH) dataset self --n 200000 --seed 2 --balance 0 $(ON)
	for m in palm index; do $(OH) dataset object --model $$m --n 1000000 --seed 0 $(ON) || exit 1; done
	$(OH) dataset object --model thumb --n 3000000 --seed 0 $(ON)
	for m in palm thumb index; do $(OH) dataset object --model $$m --n 200000 --seed 1 $(ON) || exit 1; done
	$(OH) train self --data self-n2000000-s0 --epochs 45
	$(OH) train object --model thumb --data object-thumb-n3000000-s0 --hidden 320 160 80 --epochs 100
	$(OH) train object --model index --data object-index-n1000000-s0 --hidden 320 160 80 --epochs 200
	$(OH) train object --model palm --data object-palm-n1000000-s0 --hidden 256 128 64 --epochs 100
	$(OH) export --weights ompl_handnet/weights/allegro_left.safetensors
	$(OH) evaluate --weights ompl_handnet/weights/allegro_left.safetensors --self-data self-n200000-s1 \
	  --self-uniform-data self-n200000-s2 \
	  --object-data palm=object-palm-n200000-s1 thumb=object-thumb-n200000-s1 index=object-index-n200000-s1 \
	  --out docs --figures --store
	# the right hand: the left model mirrored (no training), evaluated on the right hand's own held-out data
	$(OH) mirror --weights ompl_handnet/weights/allegro_left.safetensors --hand allegro_right \
	  --out ompl_handnet/weights/allegro_right.safetensors
	$(OH) dataset self --hand allegro_right --n 200000 --seed 1 $(ON)
	$(OH) dataset self --hand allegro_right --n 200000 --seed 2 --balance 0 $(ON)
	for m in palm thumb index; do \
	  $(OH) dataset object --hand allegro_right --model $$m --n 200000 --seed 1 $(ON) || exit 1; \
	done
	$(OH) evaluate --weights ompl_handnet/weights/allegro_right.safetensors --self-data self-n200000-s1 \
	  --self-uniform-data self-n200000-s2 \
	  --object-data palm=object-palm-n200000-s1 thumb=object-thumb-n200000-s1 index=object-index-n200000-s1 \
	  --out docs --name model_evaluation_allegro_right --store
