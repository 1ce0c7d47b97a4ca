"""The studies: the paper reproduced (numbers, readings of its gaps, figures and verdicts,
``dmpc-pitch reproduce``) and the flight envelope (``dmpc-pitch envelope``)."""
