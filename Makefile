# Two commands on a fresh machine: `make demo` and `make test`. The venv is built from nothing when missing.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench venv clean screenshot

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev,plots,dask]"
	$(PY) -m cpod_common.planning.cpod_kernels  # compile the planner's kernels once (~15 s), into numba's cache
	$(PY) -m cpod_common.planning.pomdp  # and the DESPOT solver's and its benchmark problems' (~15 s)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/cpod run --scenario t_junction

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m benchmarks

# The T-junction at the ego's first activation, rendered by the real Rerun viewer, headless: Xvfb and Mesa's
# software Vulkan. Needs the Debian packages xvfb and mesa-vulkan-drivers (sudo apt-get install xvfb
# mesa-vulkan-drivers) and pyarrow in the venv. It writes under runs/; the README's image is refreshed with
# make screenshot SHOT_PNG=docs/images/t_junction_activation.png
SHOT_RUN ?= runs/screenshot
SHOT_PNG ?= $(SHOT_RUN)/t_junction_activation.png
screenshot: $(STAMP)
	@command -v xvfb-run >/dev/null || { echo "make screenshot: xvfb-run is missing: sudo apt-get install xvfb mesa-vulkan-drivers" >&2; exit 1; }
	@ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || { echo "make screenshot: Mesa's software Vulkan is missing: sudo apt-get install mesa-vulkan-drivers" >&2; exit 1; }
	@$(PY) -c "import pyarrow" 2>/dev/null || { echo "make screenshot: pyarrow is missing: $(PY) -m pip install pyarrow" >&2; exit 1; }
	$(VENV)/bin/cpod run --scenario t_junction --ego-mode cpod --seed 0 --out $(SHOT_RUN) --run-id screenshot --quiet
	$(PY) -m cpod_common.runner.recording screenshot $(SHOT_RUN) $(SHOT_PNG)

clean:
	rm -rf $(VENV) build *.egg-info
