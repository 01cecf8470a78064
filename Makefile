# mpdem_petsc — set-up, main job, tests, benchmarks.
# `make run` and `make test` install everything first when .venv is missing or stale.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= results

# PETSc from PyPI builds from source (~12 min on 2 cores, then cached as a wheel by pip).
# No Fortran compiler needed; BLAS/LAPACK and MPI come from Debian packages.
export PETSC_CONFIGURE_OPTIONS ?= --with-fc=0 --with-debugging=0
# Open MPI refuses to run as root unless told (CI runs as root)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1

SYSTEM_PACKAGES := libopenblas-dev libopenmpi-dev openmpi-bin

.PHONY: install system-deps run test bench fuzz plots clean

install: $(STAMP)

system-deps:
	@if ! command -v mpicc >/dev/null 2>&1 || ! ldconfig -p | grep -q libopenblas; then \
	  echo "installing $(SYSTEM_PACKAGES)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(SYSTEM_PACKAGES); \
	fi

$(STAMP): pyproject.toml
	$(MAKE) system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip setuptools wheel
	$(PY) -m pip install -q numpy cython
	$(PY) -m pip install -e '.[test,plot]'
	touch $@

# main job: the report's coupled presets, results in $(OUT)/, figures beside them
run: $(STAMP)
	@mkdir -p $(OUT)
	$(PY) -m mpdem_petsc -scene fig9 -load_steps 8 -output $(OUT)/fig9.h5
	$(PY) -m mpdem_petsc -scene fig13 -load_steps 8 -output $(OUT)/fig13.h5 -quiet
	-$(PY) -m mpdem_petsc.plot $(OUT)/fig9.h5 $(OUT)/fig13.h5

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) bench/run.py

fuzz: $(STAMP)
	$(PY) bench/fuzz.py

plots: $(STAMP)
	@mkdir -p $(OUT)
	for s in fig4 fig8 fig9 fig10 fig12 fig12_unscaled fig13; do \
	  $(PY) -m mpdem_petsc -scene $$s -load_steps 8 -quiet -output $(OUT)/$$s.h5 || exit 1; done
	$(PY) -m mpdem_petsc.plot $(OUT)/*.h5

clean:
	rm -rf $(OUT) .pytest_cache
