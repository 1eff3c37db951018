"""orbacc.sim."""
