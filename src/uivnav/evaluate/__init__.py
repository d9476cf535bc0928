"""Evaluation: the closed-loop benchmark of every method (:mod:`.benchmark`), its report and
plots, and the end-to-end reproduction (:mod:`.reproduce`)."""
