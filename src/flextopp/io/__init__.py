"""Outputs: exports of a plan (:mod:`.export`) and figures (:mod:`.plots`, needs the
``plots`` extra)."""
