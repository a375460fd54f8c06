"""Plants: what the hierarchy learns to morph, behind one interface (`plants.base.Plant`).

Imported by module; nothing is imported with the package. docs/architecture.md lists the
modules of every layer.
"""
