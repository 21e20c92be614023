"""Software-in-the-loop: the generated controller as a CAN node against the Python plant.

Bus options: :mod:`dobgen.verify.sil.bus`; DBC: :mod:`dobgen.codegen.dbc`; the node's C and the
VM's guest files are the repository's ``sil/`` folder (:func:`dobgen.app.resources.sil_dir`).
"""
