"""``plan``: margins along a reconfiguration path, a path or a dock that keeps them, and its
report."""
