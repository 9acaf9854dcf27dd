"""Episodes: the agent's replan loop and the flat result record."""
