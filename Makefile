# mpdem_petsc — set-up, main job, tests, benchmarks.
# `make run` and `make test` install everything first when .venv is missing or stale.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= results

# PETSc from PyPI builds from source (~10-15 min on 2 cores, then cached as a wheel by pip).
# BLAS/LAPACK, MPI and the parallel direct solvers (MUMPS, ScaLAPACK, SuperLU_DIST) come from
# Debian packages: this machine reaches no other download site, so --download-* cannot work.
# MUMPS needs Fortran (gfortran/mpifort); CUDA is switched off even where nvcc exists.
PETSC_VERSION := 3.26.1
export PETSC_CONFIGURE_OPTIONS ?= --with-debugging=0 --with-cuda=0 --with-hip=0 --with-fortran-bindings=0 \
  --with-scalapack-lib=-lscalapack-openmpi \
  --with-mumps-include=/usr/include --with-mumps-lib=[-ldmumps,-lzmumps,-lsmumps,-lcmumps,-lmumps_common,-lpord] \
  --with-superlu_dist-include=/usr/include/superlu-dist --with-superlu_dist-lib=-lsuperlu_dist
# the external packages the build must report (PETSc.Sys.hasExternalPackage)
PETSC_EXTERNAL := mumps scalapack superlu_dist
# Open MPI refuses to run as root unless told (CI runs as root)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1

SYSTEM_PACKAGES := libopenblas-dev libopenmpi-dev openmpi-bin gfortran \
  libmumps-dev libscalapack-openmpi-dev libsuperlu-dist-dev

.PHONY: install system-deps check-petsc run test docs bench bench-truth bench-dynamics bench-wave bench-parallel bench-scale bench-identical fuzz plots clean

install: $(STAMP)

system-deps:
	@if ! dpkg -s $(SYSTEM_PACKAGES) >/dev/null 2>&1; then \
	  echo "installing $(SYSTEM_PACKAGES)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(SYSTEM_PACKAGES); \
	fi

$(STAMP): pyproject.toml
	$(MAKE) system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip setuptools wheel
	$(PY) -m pip install -q numpy cython
	$(PY) -m pip install -e '.[test,plot,docs,bench]'
	$(MAKE) check-petsc
	touch $@

# pip's wheel cache ignores PETSC_CONFIGURE_OPTIONS: a PETSc wheel cached from a build without
# MUMPS would be reused silently.  Check the build and rebuild without the cache when it lacks one.
check-petsc:
	@if ! $(PY) -c "import sys, petsc4py; petsc4py.init(); from petsc4py import PETSc; \
	  sys.exit(any(not PETSc.Sys.hasExternalPackage(p) for p in '$(PETSC_EXTERNAL)'.split()))"; then \
	  echo "PETSc lacks one of $(PETSC_EXTERNAL): rebuilding petsc and petsc4py without pip's cache"; \
	  $(PY) -m pip install --no-cache-dir --force-reinstall --no-deps petsc==$(PETSC_VERSION) petsc4py==$(PETSC_VERSION) && \
	  $(PY) -c "import sys, petsc4py; petsc4py.init(); from petsc4py import PETSc; \
	    missing = [p for p in '$(PETSC_EXTERNAL)'.split() if not PETSc.Sys.hasExternalPackage(p)]; \
	    print('PETSc external packages:', 'missing ' + ' '.join(missing) if missing else '$(PETSC_EXTERNAL)'); \
	    sys.exit(bool(missing))"; \
	else echo "PETSc has $(PETSC_EXTERNAL)"; fi

# main job: the report's coupled presets, results in $(OUT)/, figures beside them
run: $(STAMP)
	@mkdir -p $(OUT)
	$(PY) -m mpdem_petsc -scene fig9 -load_steps 8 -output $(OUT)/fig9.h5
	$(PY) -m mpdem_petsc -scene fig13 -load_steps 8 -output $(OUT)/fig13.h5 -quiet
	-$(PY) -m mpdem_petsc.plot $(OUT)/fig9.h5 $(OUT)/fig13.h5

# the suite on pytest-xdist workers, one per core (docs/design/decisions/packaging.md PK-3); the
# package byte-compiled first, so the ~300 interpreters the suite starts (CLI runs, mpiexec ranks)
# do not each compile it where PYTHONDONTWRITEBYTECODE is set.  A failure reproduces serially:
# $(PY) -m pytest -p no:xdist NODEID
test: $(STAMP)
	$(VENV)/bin/lint-imports
	$(PY) -m compileall -q mpdem_petsc tests
	$(PY) -m pytest -q -n logical --dist loadgroup

# the documentation as a website (MyST Markdown + the API reference from the docstrings);
# warnings are errors: a broken link or a docstring Sphinx cannot read fails the build
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

bench: $(STAMP)
	$(PY) bench/run.py
	$(PY) bench/truth.py
	$(PY) bench/dynamics.py
	$(PY) bench/wave.py
	$(PY) bench/parallel.py
	$(PY) bench/scale.py

# bench part i alone (waves through the overlap, issue 15): its section of bench/REPORT.md, ~5 min
bench-wave: $(STAMP)
	$(PY) bench/wave.py

# bench part h alone (calibration and truth comparison, issue 16): its section of bench/REPORT.md
bench-truth: $(STAMP)
	$(PY) bench/truth.py

# the dynamics' cost per time step and step size alone (bench/DYNAMICS.md)
bench-dynamics: $(STAMP)
	$(PY) bench/dynamics.py

# strong scaling of the parallel direct solves, the machine's ceiling, the 10^8 estimate
# (bench/PARALLEL.md; the 10^6 runs hold /tmp/big.lock); part p of the report once wired in
bench-parallel: $(STAMP)
	$(PY) bench/parallel.py

# bench part l alone (issue 22): whole-process time and memory at 10^4 … 10^6 against the plain
# scipy.sparse code of eq. 122 (bench/scipy_eq122.py), 1/2/4 ranks and the weak-scaling run, the
# issue's targets, bench/scale.json and the 10^8 projection (bench/PARALLEL.md section r); every
# 10^6 run holds /tmp/big.lock.  SCALE_ARGS="--sizes 10001,100001 --ranks 1 --repeat 2 --no-weak" is quick.
bench-scale: $(STAMP)
	$(PY) bench/scale.py $(SCALE_ARGS)

# the same numbers as commit BASE, and no run more than 2x slower (bench/identical.py: both trees' run
# lists one after the other, compared bit for bit and by wall-time ratio): make bench-identical BASE=main~3
bench-identical: $(STAMP)
	@test -n "$(BASE)" || { echo "make bench-identical: give BASE=<commit> (the tree to compare with)"; exit 2; }
	@d=$$(mktemp -d) && git worktree add -q --detach $$d/tree $(BASE) && \
	  $(PY) bench/identical.py --python $(abspath $(PY)) --pythonpath $$d/tree --out $$d/base && \
	  $(PY) bench/identical.py --python $(abspath $(PY)) --pythonpath $(CURDIR) --out $$d/this && \
	  $(PY) bench/identical.py --compare $$d/base $$d/this; rc=$$?; \
	  git worktree remove --force $$d/tree; rm -rf $$d; exit $$rc

fuzz: $(STAMP)
	$(PY) bench/fuzz.py

plots: $(STAMP)
	@mkdir -p $(OUT)
	for s in fig4 fig8 fig9 fig10 fig12 fig12_unscaled fig13; do \
	  $(PY) -m mpdem_petsc -scene $$s -load_steps 8 -quiet -output $(OUT)/$$s.h5 || exit 1; done
	$(PY) -m mpdem_petsc.plot $(OUT)/*.h5

clean:
	rm -rf $(OUT) .pytest_cache docs/_build
