"""Which designs next: the algorithm protocol, stopping rules, Pareto utilities, the pymoo algorithms, the surrogate."""
