"""One module per command; each defines ``register(app)``.

``cli.main`` discovers them, so adding a command touches only its own file.
"""
