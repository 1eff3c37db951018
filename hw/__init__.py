"""orbacc.hw."""
