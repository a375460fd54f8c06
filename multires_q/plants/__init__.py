"""Plants: what the hierarchy learns to morph, behind one interface (`plants.base.Plant`).

Modules: base (the interface and `PlantTable`), cache, naca, panel, function, neuralfoil.
Imported by module; nothing is imported with the package.
"""
