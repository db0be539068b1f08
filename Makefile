# pbvr: `make demo` builds everything into .venv/ and renders the built-in sample;
# `make test` runs every test (cargo and pytest). Nothing needs to be installed by hand
# beyond Python 3.9+ and a Rust toolchain (cargo).

VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.deps-installed
CARGO   ?= cargo
PYDEPS  := "maturin>=1.9,<2" "numpy>=1.24" "matplotlib>=3.7" "pillow>=9" "meshio>=5.3" "netCDF4>=1.6" "pytest>=7"
# CGNS and XDMF-with-HDF5 files (pip install pbvr[cgns]).
CGNSDEPS := "h5py>=3"
# MP4 movies of time series (`--movie OUT.mp4`, pip install pbvr[movies]): the ffmpeg binary
# that imageio-ffmpeg ships.
MOVIEDEPS := "imageio-ffmpeg>=0.4.9"
# The viewer (`pbvr view`, pip install pbvr[view]).
VIEWDEPS := "trame>=4,<5" "trame-rca>=2.11,<3" "trame-vuetify>=3.3,<4"
# Distributed runs (`mpiexec -n N pbvr render`, pip install pbvr[mpi]): mpi4py and MPICH's
# wheel, which brings mpiexec.
MPIDEPS := "mpi4py>=4" "mpich>=4"
# Only for the tests: the browser tests (Playwright drives the system's Chromium, installed
# with apt-get where it is missing), the VTK fallback and cross-checks (VTK's wheel; for
# users an optional extra, pip install pbvr[vtk]) and the PyVista conversions (for users an
# optional extra, pip install pbvr[pyvista]), and a Jupyter kernel for the notebook test
# (nbclient, ipykernel).
TESTDEPS := "playwright>=1.40" "vtk>=9.3" "pyvista>=0.43" "ruff>=0.6" "nbclient>=0.7" "nbformat>=5" "ipykernel>=6"
# The documentation site (`make docs`, pip install pbvr[docs]); make test checks that it builds.
DOCSDEPS := "mkdocs>=1.5" "mkdocs-material>=9" "mkdocstrings[python]>=0.24"
# `make wheel`: zig (the ziglang wheel) links the core against glibc 2.28's symbols, so the
# wheel is manylinux_2_28 on any Linux host, without a manylinux container.
WHEELDEPS := "ziglang>=0.11"
SOURCES := $(shell find crates python -name '*.rs' -o -name '*.py' -o -name Cargo.toml 2>/dev/null) Cargo.toml pyproject.toml
BUILT   := $(VENV)/.built

.PHONY: demo test test-rust test-python test-aarch64 lint build bench clean help browser stress docs wheel

help:
	@echo "make demo   build into .venv/ and render the built-in sample to pbvr-demo.png"
	@echo "make test   run the linters and the Rust and Python test suites"
	@echo "make lint   ruff (Python) and clippy (Rust)"
	@echo "make stress the slow fault matrix (every reader's files truncated, bit-flipped, zeroed)"
	@echo "make bench  run the benchmarks (bench/README.md; QUICK=1 for the small cases)"
	@echo "make docs   build the documentation site into site/ (warnings are errors)"
	@echo "make wheel  build a manylinux_2_28 abi3 wheel into dist/"

$(PY):
	@command -v python3 >/dev/null || { echo "pbvr: python3 (3.9+) is needed"; exit 1; }
	python3 -m venv $(VENV)

$(STAMP): $(PY) Makefile
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(PYDEPS) $(CGNSDEPS) $(MOVIEDEPS) $(VIEWDEPS) $(MPIDEPS) $(TESTDEPS) $(DOCSDEPS)
	touch $@

$(BUILT): $(STAMP) $(SOURCES)
	@command -v $(CARGO) >/dev/null || { echo "pbvr: cargo (Rust) is needed: https://rustup.rs"; exit 1; }
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH $(VENV)/bin/maturin develop --release -q
	@# The package's bytecode, as an installer writes it: an editable install compiles
	@# nothing, and where PYTHONDONTWRITEBYTECODE is set every run would compile every module.
	$(PY) -m compileall -q python/pbvr
	touch $@

build: $(BUILT)

demo: $(BUILT)
	$(VENV)/bin/pbvr render --tetrahedra --field density --azimuth -50 --elevation 35 --zoom 1.1 \
		--range 0.9:3.0 --opacity 0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6 --colormap turbo --repetitions 144 \
		--stats pbvr-demo.json -o pbvr-demo.png --force

test-rust:
	$(CARGO) test -p pbvr-core --release
	# Every test again on the portable SIMD path (the unit tests compare each path too).
	PBVR_SIMD=portable $(CARGO) test -p pbvr-core --release

# The core built for aarch64 and its unit tests run under qemu-user (not part of `make test`):
# the Rust target through rustup, Debian's cross compiler and qemu where apt-get may run.
A64_ENV = CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
	CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
test-aarch64:
	rustup target add aarch64-unknown-linux-gnu
	@command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 && command -v qemu-aarch64 >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    apt-get install -y -q gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user >/dev/null; } || \
	  { echo "pbvr: no aarch64 cross compiler or qemu-aarch64 (apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)"; exit 1; }
	$(A64_ENV) $(CARGO) test -p pbvr-core --target aarch64-unknown-linux-gnu --lib

# Chromium for the browser tests: Debian's package, where it is missing and apt-get may run;
# elsewhere the browser tests are skipped and say why.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    { apt-get install -y -q chromium >/dev/null 2>&1 || \
	      { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1; }; } ; } || \
	  echo "pbvr: no Chromium (apt-get install chromium): the browser tests will be skipped"

test-python: $(BUILT) browser
	$(PY) -m pytest -q

# The linters: ruff over the package, the tests, the benchmarks and the tools (pyproject.toml), clippy
# over the Rust crates with warnings as errors.
lint: $(STAMP)
	$(VENV)/bin/ruff check python tests bench tools stress
	@if $(CARGO) clippy --version >/dev/null 2>&1; then \
	  $(CARGO) clippy -q -p pbvr-core -p pbvr-py --release -- -D warnings; \
	else echo "pbvr: no clippy (rustup component add clippy): the Rust lint is skipped"; fi

test: lint test-rust test-python

# The site: mkdocs.yml; the gallery's scripts (docs/gallery/) run as it is built.
docs: $(BUILT)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict

wheel: $(STAMP)
	@command -v $(CARGO) >/dev/null || { echo "pbvr: cargo (Rust) is needed: https://rustup.rs"; exit 1; }
	$(PY) -m pip install -q $(WHEELDEPS)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH $(VENV)/bin/maturin build \
		--release --zig --compatibility manylinux_2_28 -i $(PY) --out dist

# The slow fault matrix (stress/): its counts are printed per source.
stress: $(BUILT)
	$(PY) -m pytest -q -s stress

# The benchmarks (bench/README.md): every suite of bench/run.py, then the generated index
# bench/results/README.md. QUICK=1: the small cases, written to bench/results/quick/;
# SUITES=a,b: only those; OTHER=DIR: the checkout bench/front_ends.py compares with;
# LARGE=DIR: the paper-scale meshes of tools/make_large.py (default /work/large).
bench: $(BUILT)
	$(PY) bench/run.py $(if $(QUICK),--quick) $(if $(SUITES),--suites $(SUITES)) \
		$(if $(OTHER),--other $(OTHER)) $(if $(LARGE),--large $(LARGE))

clean:
	rm -rf $(VENV) target site dist pbvr-demo.png pbvr-demo.json
