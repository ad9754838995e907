# One image for every cpod service; docker-compose.yml picks the service by its command.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
COPY pyproject.toml README.md ./
COPY cpod_common ./cpod_common
COPY services ./services
COPY benchmarks ./benchmarks
COPY scenarios ./scenarios
# a normal install: the scenarios travel inside the package (cpod_common/scenario_files)
RUN pip install . && python -m cpod_common.planning.cpod_kernels && python -m cpod_common.planning.pomdp  # compile the planner's and the solver's kernels into the image

# results land here; mount ./runs over it
VOLUME ["/app/runs"]
CMD ["cpod", "scenarios"]
