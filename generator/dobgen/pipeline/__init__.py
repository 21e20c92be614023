"""The design pipeline: spec -> plant -> the loop that runs -> the DO method -> the design.

``design`` runs the stages in order and returns the method-agnostic ``Design``,
``design_json`` writes and reads design.json (every matrix, the certificate, the metrics),
and ``schema`` holds the versioned JSON schemas of design.json and model.json checked on read.
"""
