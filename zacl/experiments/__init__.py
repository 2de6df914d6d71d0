"""Experiments the library ships: the paper's Table 1 (:mod:`zacl.experiments.table1`)."""
