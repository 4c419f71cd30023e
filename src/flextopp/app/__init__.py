"""The application layer: the command line (:mod:`.cli`), case files (:mod:`.casefile`),
outputs (:mod:`.outputs`), many plans at once on Dask (:mod:`.batch`, :mod:`.sweep`), the
paper's tables (:mod:`.reproduce`) and execution on the simulated elastic robot
(:mod:`.simulate`)."""
