"""The application layer: the command line (:mod:`.cli`), case files (:mod:`.casefile`),
outputs (:mod:`.outputs`), many plans at once on Dask (:mod:`.batch`, :mod:`.sweep`), the
paper's tables (:mod:`.reproduce`), the case files shipped (:mod:`.examples`) and the TOML
key-line scanner (:mod:`.tomllines`).  The library API it uses lives below it:
:mod:`flextopp.segments` and :mod:`flextopp.simulation`."""
