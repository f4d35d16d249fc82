"""The paper's validation experiments with an estimator in the loop (Sec. V, Tables II-V):
free-motion, spiral, guide and insert, each a recipe-like episode on any Backend, each
scored against the mounted F/T sensor; `report` turns their outputs into the tables."""
