"""Sets and regions: the terminal set X_f (Algorithm 1), X_N (Algorithm 2), the feasible region of a design."""
