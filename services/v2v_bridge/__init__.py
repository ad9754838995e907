"""The V2V bridge service: the emulated radio link, on demand, with metered bytes (``python -m services.v2v_bridge``)."""
