"""The project's experiments as importable code: each script in ``scripts/`` is a thin shell over one module here."""
