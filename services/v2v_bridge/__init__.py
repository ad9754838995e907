"""The v2v_bridge service (a Zenoh process): not built yet; see docs/architecture.md."""
