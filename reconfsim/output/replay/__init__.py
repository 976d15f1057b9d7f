"""The meshcat view of a result: the live viewer, the standalone HTML replay, the scene."""
