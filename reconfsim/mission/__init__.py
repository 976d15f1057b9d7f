"""A mission (a ``[[phase]]`` list: the whole cycle of Fig. 1): the runner of its phases, its
run kind and summary, its timeline figure."""
