"""Configuration: a rig profile read, unit-checked and validated once (``load_profile``), the
transducer channels built from it, and the one YAML reader."""
