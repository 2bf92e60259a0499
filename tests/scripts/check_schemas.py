#!/usr/bin/env python3
"""Validates JSON files against one of the project's JSON Schemas (docs/schemas) with the
`jsonschema` package (PyPI) and prints {file: [errors]} as JSON; exit 1 if any file fails.

    python3 tests/scripts/check_schemas.py docs/schemas/asset.schema.json assets/builtin/*/asset.json
"""
import json
import sys

import jsonschema


def main(schema_path, files):
    schema = json.load(open(schema_path))
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    report = {}
    for f in files:
        doc = json.load(open(f))
        report[f] = [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(doc)]
    print(json.dumps(report))
    sys.exit(1 if any(report.values()) else 0)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
