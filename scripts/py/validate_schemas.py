#!/usr/bin/env python3
"""Every JSON message of chainrig recordings against the schema stored with it.

  validate_schemas.py PATH...
      Read each recording with mcap.reader.make_reader; for every channel
      whose message encoding is json, check its schema (encoding jsonschema)
      against the JSON Schema 2020-12 metaschema and validate every message
      of the channel against it with jsonschema's Draft202012Validator, an
      implementation independent of the one that wrote the schemas. Prints a
      JSON summary on stdout: per topic the schema's name and the messages
      validated, per topic the count of each "type" value its messages carry
      (the event kinds), and the problems. Exit 1 on any problem, or when a
      recording has no JSON channel.
"""

import json
import sys
from collections import Counter, defaultdict

from jsonschema import Draft202012Validator
from jsonschema.exceptions import SchemaError, best_match
from mcap.reader import make_reader


def validate(paths):
    problems = []
    topics = {}
    kinds = defaultdict(Counter)
    for path in paths:
        validators = {}
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
                if channel.message_encoding != "json":
                    continue
                topic = channel.topic
                where = f"{path}: {topic} seq {message.sequence}"
                if channel.id not in validators:
                    validators[channel.id] = None
                    if schema is None or schema.encoding != "jsonschema":
                        problems.append(f"{path}: {topic}: no jsonschema schema")
                        continue
                    try:
                        doc = json.loads(schema.data)
                        Draft202012Validator.check_schema(doc)
                    except (ValueError, SchemaError) as e:
                        problems.append(f"{path}: {topic}: bad schema {schema.name}: {e}")
                        continue
                    validators[channel.id] = Draft202012Validator(doc)
                    t = topics.setdefault(topic, {"schema_name": schema.name, "messages": 0})
                    if t["schema_name"] != schema.name:
                        problems.append(f"{path}: {topic}: schema {schema.name}, elsewhere {t['schema_name']}")
                v = validators[channel.id]
                if v is None:
                    continue
                try:
                    msg = json.loads(message.data)
                except ValueError as e:
                    problems.append(f"{where}: bad JSON: {e}")
                    continue
                err = best_match(v.iter_errors(msg))
                if err is not None:
                    at = "/".join(str(p) for p in err.absolute_path)
                    problems.append(f"{where}: at '{at}': {err.message}")
                    continue
                topics[topic]["messages"] += 1
                if isinstance(msg, dict) and isinstance(msg.get("type"), str):
                    kinds[topic][msg["type"]] += 1
        if not validators:
            problems.append(f"{path}: no JSON channel")
    for p in problems[:20]:
        print(f"PROBLEM: {p}", file=sys.stderr)
    print(
        json.dumps(
            {
                "topics": topics,
                "kinds": {t: dict(c) for t, c in kinds.items()},
                "problems": len(problems),
                "first_problems": problems[:20],
            }
        )
    )
    return 1 if problems else 0


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(validate(sys.argv[1:]))
