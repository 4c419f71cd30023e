"""The examples, installed as the data package ``flextopp.examples_data`` (pyproject.toml's
``package-dir``; this file makes it a regular package, which an editable install needs).
``flextopp examples`` lists them and ``flextopp examples --copy DIR`` copies them."""
