"""Configuration: a rig profile's sections checked and unit-converted (the schema), the
transducer channels built from it, and the one YAML reader; hil.profiles loads a profile
with them."""
