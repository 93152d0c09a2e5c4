from pathlib import Path

from hrirobust.cli.manpages import generate

MAN = Path(__file__).resolve().parent.parent / "man"


def test_man_pages_match_the_cli(tmp_path):
    written = generate(tmp_path)
    fresh = {p.name: p.read_text() for p in written}
    committed = {p.name: p.read_text() for p in MAN.glob("*.1")}
    assert set(fresh) == set(committed), "man/ is out of date: run `make man`"
    for name, text in fresh.items():
        assert committed[name] == text, f"man/{name} is out of date: run `make man`"
    assert "hrirobust.1" in fresh and "hrirobust-recipe-run.1" in fresh
