"""The ego vehicle's service: its agent, on-demand V2V subscriptions, and its own byte count (``python -m services.ego``)."""
