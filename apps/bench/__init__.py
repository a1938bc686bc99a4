"""``quadpend bench``: one versioned suite of seeded tasks, one scorecard for any controller or policy.

- :mod:`.suite`: the suite file (``bench/v1.yaml``), its schema and its digest;
- :mod:`.targets`: what can be scored (a shipped controller, ``module:Class``, a scenario's
  controller, a policy ``module:function``);
- :mod:`.plan`: suite x targets -> the runs (on the sweep engine) and which cell each one serves;
- :mod:`.compute`: a controller's own step time, as a ratio to the LQR in the same process;
- :mod:`.scorecard`: the schema-versioned ``scorecard.json`` and its Markdown and HTML renderings;
- :mod:`.compare`: ``quadpend bench compare BASE NEW``, exact and paired tests, exit 1 on a regression;
- :mod:`.command`: the command itself.
"""
