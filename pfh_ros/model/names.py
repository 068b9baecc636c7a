"""The names the model and its users share, in a module that imports nothing: any module takes
them from here without importing a model."""

#: The stages from the stack to the output, in the order of every per-stage array: the piezo
#: stack (PSA), the flexure amplifier (APA) and the hydraulic amplifier (PHA).
STAGES: tuple[str, ...] = ("psa", "apa", "pha")

#: The input holds of a discretisation, as :func:`scipy.signal.cont2discrete` names them.
HOLDS: tuple[str, ...] = ("zoh", "foh")
