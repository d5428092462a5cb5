"""The command lines ``formclosure-plan`` and ``formclosure-batch``, and the figure of a plan."""
