"""Drive readers, the replay pipeline and its outputs."""
