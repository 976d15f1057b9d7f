"""A closed-chain mechanism (``mode = "mechanism"``): its run kind, diagnostics, summary and
figures."""
