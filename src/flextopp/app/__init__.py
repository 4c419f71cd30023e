"""The application layer: the command line (:mod:`.cli`), case files (:mod:`.casefile`), the
paper's tables (:mod:`.reproduce`) and execution on the simulated elastic robot
(:mod:`.simulate`)."""
