#!/usr/bin/env python3
"""Checks HTTP answers against an OpenAPI 3.1 document with the `jsonschema` package (PyPI): each
answer's body must validate against the schema the document gives for its route, method and
status (its first media type). Prints {"checked": n, "failures": [...]} as JSON; exit 1 on any failure.

    python3 tests/scripts/check_openapi_answers.py openapi.json answers.json

answers.json: [{"route": "/v1/jobs/{id}", "method": "get", "status": 200, "body": {...}}, ...]
"""
import json
import sys

import jsonschema
import referencing
from referencing.jsonschema import DRAFT202012

BASE = "urn:imaginarium:openapi"


def pointer(*parts):
    return "/".join(str(p).replace("~", "~0").replace("/", "~1") for p in parts)


def main(doc_path, answers_path):
    doc = json.load(open(doc_path))
    answers = json.load(open(answers_path))
    registry = referencing.Registry().with_resource(BASE, DRAFT202012.create_resource(doc))
    failures = []
    for a in answers:
        route, method, status = a["route"], a["method"], str(a["status"])
        response = doc.get("paths", {}).get(route, {}).get(method, {}).get("responses", {}).get(status)
        if response is None:
            failures.append(f"{method} {route} {status}: not in the document")
            continue
        media = next(iter(response.get("content", {})), None)
        if media is None:
            failures.append(f"{method} {route} {status}: no content described")
            continue
        ref = {"$ref": f"{BASE}#/" + pointer("paths", route, method, "responses", status, "content", media, "schema")}
        validator = jsonschema.Draft202012Validator(ref, registry=registry)
        for e in validator.iter_errors(a["body"]):
            failures.append(f"{method} {route} {status}: {'/'.join(map(str, e.absolute_path))}: {e.message}")
    print(json.dumps({"checked": len(answers), "failures": failures}))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
