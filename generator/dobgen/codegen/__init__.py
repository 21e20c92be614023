"""Embedded C from a design: realization, controller structure, number format, templates.

``realization`` gives the controller that runs, ``structures`` and ``program`` turn each part
into straight-line row programs, ``numformat`` holds float32, Q31 and Q15, ``generate`` renders
the C, Unity tests, Makefile, model.json and DBC (``dbc``), ``cmodel`` steps the generated
controller in Python exactly like its C, ``contracts`` gives the ACSL bound boxes, and the
``multi_*`` modules do the same for n-actuator multirate controllers.
"""
