"""The command line ``formclosure-plan`` and its figure (matplotlib, imported only for ``--plot``)."""
