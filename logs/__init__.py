"""Flight recorder and review: MCAP, Rerun, replay, figures."""
