"""The ego service (a Zenoh process): not built yet; see docs/architecture.md."""
