"""The paper's evaluation: the baselines it compares STAR against (``baselines``), the
Fig. 7 / 8 / 9 tables (``bench``, the ``star-bench`` command) and their plots
(``figures``). Nothing outside this package imports it."""
