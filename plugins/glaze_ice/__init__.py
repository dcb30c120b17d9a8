"""Glaze physics stages (paper §3.1–3.2.3): rain emission, sticking, heat-balance freezing, melting."""
