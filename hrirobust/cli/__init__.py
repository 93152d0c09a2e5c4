"""The typer CLI: a thin shell over the library (parse -> config -> run -> artifacts).

Every module here that defines `register(app)` is a verb group and is discovered by `main.py`;
`ORDER` (an int) places its verbs in `--help`.
"""
