"""Controllers, estimators and the models they are designed on (never MuJoCo internals)."""
