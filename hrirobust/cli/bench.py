"""`hrirobust bench NAME`: speed benchmarks, each against its peer in the same run."""


import json
import sys
from typing import Annotated

import typer

from hrirobust.cli.options import Json, Quick
from hrirobust.cli.output import emit
from hrirobust.core.errors import UsageError

ORDER = 85


def register(app: typer.Typer) -> None:
    from hrirobust.bench import discover

    benches = discover()
    if not benches:  # no placeholder verb before the first benchmark exists
        return
    listing = "; ".join(f"{n}: {m.DESCRIPTION}" for n, m in benches.items())

    @app.command("bench", rich_help_panel="Glue", help=f"Run a benchmark against its peer in the same run. Benchmarks: {listing}."
                 "\n\nExample: hrirobust bench ppo --quick --json")
    def bench(
        name: Annotated[str, typer.Argument(help=f"One of: {', '.join(benches)}.", show_default=False)],
        quick: Quick = False,
        as_json: Json = False,
    ) -> None:
        if name not in benches:
            raise UsageError(f"no benchmark {name!r}; choose one of {', '.join(benches)}")
        result = benches[name].run(quick=quick)
        emit(result, "human", title=f"bench {name}{' (quick)' if quick else ''}")
        if as_json:
            sys.stdout.write(json.dumps({"bench": name, "quick": quick, **result}, default=str) + "\n")
