"""pytest at the repository root: the doctests of the package (``--doctest-modules``).

``bayes_gpdm/__main__.py`` runs the command line when imported, so it is not collected.
"""

collect_ignore = ["bayes_gpdm/__main__.py"]
