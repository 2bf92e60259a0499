#!/usr/bin/env python3
"""Runs schemathesis (PyPI) with the arguments given, as its `st` command would, without relying on
where pip put that command:

    python3 tests/scripts/schemathesis_run.py run http://127.0.0.1:8080/openapi.json --max-examples 25
"""
from schemathesis.cli import schemathesis

if __name__ == "__main__":
    schemathesis()
