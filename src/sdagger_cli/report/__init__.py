"""``sdagger report``: tables and figures of a results tree (entry point: ``build.write_report``).

``read`` (finished runs, through runs.records and runs.rundir), ``stats`` (t-intervals),
``fmt`` and ``names`` (how numbers and algorithms are written), ``table`` (a table rendered
by pandas), ``tables``, ``figures``, ``paper_values`` (the published numbers) and ``build``.
"""
