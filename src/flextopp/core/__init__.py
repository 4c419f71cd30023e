"""Stages 3 and 4 of the pipeline: path-projected dynamics (:mod:`.dynamics`), the one table of
monomials and every signal in canonical form (:mod:`.quantities`), bounds and the methods
R, IC, ED as canonical constraints (:mod:`.constraints`).  The core knows no solver."""
