"""docs/contracts.md is what docs/make_contracts.py renders from the code: it cannot drift."""

from pathlib import Path

from make_contracts import render

from groundstation.protocol import all_payloads

ROOT = Path(__file__).resolve().parents[2]


def test_committed_page_is_the_rendered_page():
    page = (ROOT / "docs" / "contracts.md").read_text()
    assert page == render(), ("docs/contracts.md is stale: regenerate it with "
                              "`.venv/bin/python docs/make_contracts.py > docs/contracts.md`")


def test_every_registered_payload_and_field_is_documented():
    page = render()
    for kind, spec in all_payloads().items():
        assert f"### `{kind}`: {spec.cls.__name__}" in page
        assert f"Key `{spec.key}`" in page
        assert f"| `{spec.key}` | `{kind}` |" in page  # its row in the key-space table
        for name, _ in spec.fields:
            assert f"| `{name}` |" in page
