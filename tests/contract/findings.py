"""Summarises a Schemathesis NDJSON report into the findings a schema author needs.

    findings.py REPORT.ndjson --openapi URL_OR_FILE [--server-log FILE] > findings.md

Every test case of the report is read (not only the first failure Schemathesis prints per
operation), and the failures are grouped:

1. server-wide: what goes wrong the same way on every operation (integer fields given as `1.0`,
   the request `Content-Type`, the image object);
2. per operation and field, what the document accepts and the server refuses (positive cases the
   server answered 4xx), with the document's schema of the field, the server's message and one
   example (the shortest body);
3. per operation, what the document refuses and the server accepts (negative cases answered
   2xx or 413), with the mutation Schemathesis made;
4. every other failed check (server errors, undocumented status codes or content types,
   responses off their schema, ...), and the 5xx lines of the server log.

Messages are normalised (the value after "got", array indices, numbers inside backticks) so one
rule makes one line; the count says how many cases hit it.
"""

from __future__ import annotations

import argparse
import base64
import collections
import json
import re
import sys
import urllib.request
from dataclasses import dataclass, field

# The image object's properties: a message about one of them (or about the object) is a finding
# about ImageInput itself, the same on every operation.
IMAGE_LEAVES = {"data", "raw", "width", "height", "channels"}
# What the server says about an image object as a whole (other messages on an image field are the
# operation's own rules, such as "is required for kind mask").
IMAGE_MESSAGES = re.compile(
    r"an image needs data|either data or raw|go with raw, not with data|pixels exceeds the limit|image is empty|"
    r"not a PNG|invalid base64|truncated|decod"
)
INTEGRAL_FLOAT = re.compile(r"invalid type: floating point `[^`]*`, expected (u8|u16|u32|u64|usize|i32|i64|integer)")


def norm_field(f: str) -> str:
    return re.sub(r"\[\d+\]", "[i]", f or "")


def norm_message(m: str) -> str:
    m = m or ""
    m = re.sub(r"got .*$", "got …", m)
    m = re.sub(r"`[^`]*`", "`…`", m)
    m = re.sub(r"invalid length \d+", "invalid length N", m)
    m = re.sub(r"holds about \d+ bytes but \d+ x \d+ x (\d+) f32 needs \d+", r"holds about N bytes but W x H x \1 f32 needs M", m)
    m = re.sub(r"\d+ x \d+ = \d+ pixels", "W x H = N pixels", m)
    m = re.sub(r"image is empty \(\d+ x \d+\)", "image is empty (W x H)", m)
    m = re.sub(r"has \d+ entries; row \d+ has \d+", "has N entries; row 0 has M", m)
    m = re.sub(r"Invalid symbol \d+, offset \d+\.?", "Invalid symbol …", m)
    m = re.sub(r"Invalid (last symbol|padding|byte) .*", r"Invalid \1 …", m)
    m = re.sub(r"line \d+ column \d+", "line L column C", m)
    m = re.sub(r"at least low \([^)]*\)", "at least low (…)", m)
    m = re.sub(r"\(\d+ x \d+\)", "(W x H)", m)
    m = re.sub(r"\b\d+x\d+x\d+\b", "WxHxC", m)
    m = re.sub(r"\b\d+x\d+\b", "WxH", m)
    return m


def abbreviate(value, limit: int = 48):
    """The body with long strings (base64 images) shortened."""
    if isinstance(value, str):
        if len(value) <= limit:
            return value
        kind = "PNG" if value.startswith("iVBORw0KGgo") else "base64"
        return f"<{kind}, {len(value)} chars>"
    if isinstance(value, dict):
        return {k: abbreviate(v, limit) for k, v in value.items()}
    if isinstance(value, list):
        if len(value) > 12:
            return [abbreviate(v, limit) for v in value[:12]] + [f"… {len(value) - 12} more"]
        return [abbreviate(v, limit) for v in value]
    return value


def compact(value, limit: int = 700) -> str:
    s = json.dumps(abbreviate(value), ensure_ascii=False, separators=(", ", ": "))
    return s if len(s) <= limit else s[:limit] + " …"


def field_value(body, path: str):
    """The value at a problem's field path (`steps[2].sigma`), or a marker when absent."""
    node = body
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", path or ""):
        if part.startswith("["):
            i = int(part[1:-1])
            if not isinstance(node, list) or i >= len(node):
                return "<absent>"
            node = node[i]
        else:
            if not isinstance(node, dict) or part not in node:
                return "<absent>"
            node = node[part]
    return node


class Doc:
    """The OpenAPI document, for the schema of a request field."""

    def __init__(self, doc: dict):
        self.doc = doc

    def deref(self, s):
        seen = 0
        while isinstance(s, dict) and "$ref" in s and seen < 20:
            target = s["$ref"].lstrip("#/").split("/")
            node = self.doc
            for t in target:
                node = node.get(t, {})
            rest = {k: v for k, v in s.items() if k != "$ref"}
            s = {**node, **rest} if rest else node
            seen += 1
        return s

    def request_schema(self, label: str):
        method, path = label.split(" ", 1)
        op = self.doc.get("paths", {}).get(path, {}).get(method.lower(), {})
        return op.get("requestBody", {}).get("content", {}).get("application/json", {}).get("schema")

    def alternatives(self, s):
        s = self.deref(s)
        if not isinstance(s, dict):
            return []
        alts = s.get("oneOf") or s.get("anyOf")
        if alts:
            out = []
            for a in alts:
                out.extend(self.alternatives(a))
            return out
        return [s]

    def field_schema(self, label: str, path: str, body):
        s = self.request_schema(label)
        node_value = body
        for part in re.findall(r"[^.\[\]]+|\[\d+\]", path or ""):
            alts = [a for a in self.alternatives(s) if a.get("type") != "null"]
            if part.startswith("["):
                items = [a.get("items") for a in alts if a.get("items") is not None]
                if not items:
                    return None
                s = items[0]
                i = int(part[1:-1])
                node_value = node_value[i] if isinstance(node_value, list) and i < len(node_value) else None
                continue
            cands = [a for a in alts if part in a.get("properties", {})]
            if not cands:
                return None
            chosen = cands[0]
            if len(cands) > 1 and isinstance(node_value, dict):
                for c in cands:
                    ok = True
                    for k, v in node_value.items():
                        ps = self.deref(c.get("properties", {}).get(k, {}))
                        if isinstance(ps, dict) and "enum" in ps and v not in ps["enum"]:
                            ok = False
                        if isinstance(ps, dict) and "const" in ps and v != ps["const"]:
                            ok = False
                    if ok:
                        chosen = c
                        break
            s = chosen["properties"][part]
            node_value = node_value.get(part) if isinstance(node_value, dict) else None
        return s

    def is_image_field(self, label: str, path: str, body, message: str = "") -> bool:
        """Whether `path` is a property of an `ImageInput`, or one with a message about images."""
        parts = re.findall(r"[^.\[\]]+|\[\d+\]", path or "")
        for n in (len(parts), len(parts) - 1):
            if n <= 0:
                continue
            if n < len(parts) and parts[-1] not in IMAGE_LEAVES:
                continue
            if n == len(parts) and not (message and IMAGE_MESSAGES.search(message)):
                continue
            sub = "".join(p if p.startswith("[") else "." + p for p in parts[:n]).lstrip(".")
            s = self.field_schema(label, sub, body)
            if s is not None and any(
                isinstance(a, dict) and a.get("$ref", "").endswith("/ImageInput") for a in self.raw_alternatives(s)
            ):
                return True
        return False

    def raw_alternatives(self, s, depth: int = 0):
        """`s` and its oneOf/anyOf members, references not followed."""
        out = [s]
        if isinstance(s, dict) and depth < 4:
            for a in s.get("oneOf") or s.get("anyOf") or []:
                out.extend(self.raw_alternatives(a, depth + 1))
        return out

    def describe(self, s, depth: int = 0) -> str:
        """A one-line summary of a schema: type, format, bounds, enum, items."""
        if s is None:
            return "(not in the document)"
        name = s["$ref"].split("/")[-1] if isinstance(s, dict) and "$ref" in s else None
        s = self.deref(s)
        if not isinstance(s, dict):
            return str(s)
        alts = s.get("oneOf") or s.get("anyOf")
        if name and alts:
            return name
        if alts and depth < 3:
            return " | ".join(self.describe(a, depth + 1) for a in alts)
        t = s.get("type", "any")
        t = "/".join(t) if isinstance(t, list) else t
        parts = [name or t]
        if name and t != "object":
            parts = [f"{name} ({t})"]
        if "format" in s:
            parts.append(f"format {s['format']}")
        for k, sym in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
            if k in s:
                parts.append(f"{sym} {s[k]}")
        for k in ("minItems", "maxItems", "minLength", "maxLength", "multipleOf"):
            if k in s:
                parts.append(f"{k} {s[k]}")
        if "enum" in s:
            parts.append("enum " + json.dumps(s["enum"]))
        if "const" in s:
            parts.append("const " + json.dumps(s["const"]))
        if "items" in s and depth < 3:
            parts.append("items: " + self.describe(s["items"], depth + 1))
        if "prefixItems" in s:
            parts.append(f"prefixItems x{len(s['prefixItems'])}")
        return ", ".join(parts)


@dataclass
class Group:
    count: int = 0
    example: object = None
    example_len: int = 1 << 60
    extra: dict = field(default_factory=dict)

    def add(self, body, **extra):
        self.count += 1
        n = len(json.dumps(abbreviate(body), default=str))
        if n < self.example_len:
            self.example_len = n
            self.example = body
            self.extra = extra


def decode_json(content):
    if not isinstance(content, dict) or "$base64" not in content:
        return None
    try:
        return json.loads(base64.b64decode(content["$base64"]))
    except (ValueError, UnicodeDecodeError):
        return None


def decode_text(content, limit=400):
    if not isinstance(content, dict) or "$base64" not in content:
        return ""
    raw = base64.b64decode(content["$base64"])
    return raw[:limit].decode("utf-8", "replace")


def iter_cases(path):
    with open(path) as f:
        for line in f:
            event = json.loads(line)
            if "ScenarioFinished" not in event:
                continue
            rec = event["ScenarioFinished"].get("recorder") or {}
            label = rec.get("label", "?")
            for cid, case in rec.get("cases", {}).items():
                inter = rec.get("interactions", {}).get(cid)
                checks = rec.get("checks", {}).get(cid, [])
                yield label, case["value"], inter, checks


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("ndjson", nargs="+")
    ap.add_argument("--openapi", required=True)
    ap.add_argument("--server-log")
    args = ap.parse_args()

    src = args.openapi
    if src.startswith("http"):
        with urllib.request.urlopen(src, timeout=10) as r:
            doc = Doc(json.load(r))
    else:
        with open(src) as f:
            doc = Doc(json.load(f))

    totals = collections.Counter()
    statuses = collections.Counter()
    positive: dict[tuple, Group] = collections.defaultdict(Group)  # (op, field, status, msg)
    image_wide: dict[tuple, Group] = collections.defaultdict(Group)  # (msg, status) -> ops
    image_ops: dict[tuple, set] = collections.defaultdict(set)
    integral: dict[tuple, Group] = collections.defaultdict(Group)  # (op, field)
    negative: dict[tuple, Group] = collections.defaultdict(Group)  # (op, description)
    content_type: dict[tuple, Group] = collections.defaultdict(Group)
    content_type_ops: dict[tuple, set] = collections.defaultdict(set)
    other: dict[tuple, Group] = collections.defaultdict(Group)  # (check, op, title, message)
    info = {}

    for path in args.ndjson:
        with open(path) as f:
            first = json.loads(f.readline())
        info.update(first.get("Initialize", {}))
        for label, case, inter, checks in iter_cases(path):
            meta = case.get("meta") or {}
            mode = meta.get("generation", {}).get("mode")
            phase = meta.get("phase", {})
            totals[(phase.get("name"), mode)] += 1
            resp = (inter or {}).get("response") or {}
            status = resp.get("status_code")
            statuses[status] += 1
            body = case.get("body")
            failed = {c["name"]: c for c in checks if c.get("status") == "failure"}

            if "positive_data_acceptance" in failed:
                problem = decode_json(resp.get("content")) or {}
                errors = problem.get("errors") or [{"field": "body", "message": problem.get("detail", "")}]
                for err in errors:
                    fpath, msg = err.get("field", ""), err.get("message", "")
                    nf, nm = norm_field(fpath), norm_message(msg)
                    value = field_value(body, fpath)
                    if INTEGRAL_FLOAT.search(msg):
                        integral[(label, nf)].add(body, value=value, message=msg, field=fpath)
                    elif doc.is_image_field(label, fpath, body, msg) and not re.search(
                        r"must be the size|must have|needs \d+ channels|same size|at least", msg
                    ):
                        key = (nm, status)
                        image_wide[key].add(body, value=value, message=msg, field=fpath, op=label)
                        image_ops[key].add(f"{label} `{nf}`")
                    else:
                        positive[(label, nf, status, nm)].add(body, value=value, message=msg, field=fpath)

            data = phase.get("data") or {}
            ran = {c["name"] for c in checks}
            # Schemathesis runs only some checks on a case whose header is mutated; a body it
            # parsed whatever the Content-Type said is the same finding.
            content_type_case = str(data.get("scenario", "")).endswith("content_type")
            if "negative_data_rejection" in failed or (
                content_type_case and "negative_data_rejection" not in ran and status is not None and status < 300
            ):
                desc = data.get("description") or "?"
                if data.get("parameter_location") == "header" and "Content-Type" in desc:
                    if label.startswith("GET "):
                        continue  # no body to type
                    key = (desc, status)
                    content_type[key].add(body, headers=(inter or {}).get("request", {}).get("headers"))
                    content_type_ops[key].add(label)
                else:
                    negative[(label, desc, status)].add(
                        body,
                        mutations=data.get("mutations"),
                        location=data.get("location"),
                        response=decode_text(resp.get("content"), 300),
                    )

            for name, c in failed.items():
                if name in ("positive_data_acceptance", "negative_data_rejection"):
                    continue
                fail = (c.get("failure_info") or {}).get("failure") or {}
                msg = fail.get("message", "")
                key = (name, label, fail.get("title", ""), norm_message(msg.split("\n")[0]))
                req = (inter or {}).get("request") or {}
                other[key].add(
                    body,
                    status=status,
                    message=msg,
                    method=req.get("method"),
                    uri=req.get("uri"),
                    headers=req.get("headers"),
                    response=decode_text(resp.get("content"), 400),
                    response_headers=resp.get("headers"),
                )

    out = []
    w = out.append
    w("# Schemathesis findings\n")
    w(f"- Schemathesis {info.get('schemathesis_version', '?')}, seed {info.get('seed', '?')}")
    w(f"- command: `{info.get('command', '?')}`")
    total = sum(totals.values())
    w(f"- {total} test cases: " + ", ".join(f"{p} {m} {n}" for (p, m), n in sorted(totals.items(), key=str)))
    w("- answers: " + ", ".join(f"{s}: {n}" for s, n in sorted(statuses.items(), key=lambda x: (x[0] is None, x[0] or 0))))
    w("- Images in generated bodies were swapped for real ones (tests/contract/hooks.py), one in ten left as generated.")
    w("- Examples are the shortest body seen for each rule; `<PNG, N chars>` is a base64 PNG, `<base64, N chars>` raw f32 samples.\n")

    # 1. Server-wide.
    w("## 1. Server-wide\n")
    if integral:
        n = sum(g.count for g in integral.values())
        w("### 1.1 Integer fields refuse integral numbers written with a fraction (`1.0`)\n")
        w(
            f"{n} positive cases. JSON Schema counts `1.0` as an `integer` (2020-12 §6.1.1), but serde refuses a float "
            "for a u8/u32/usize field (`invalid type: floating point `1.0`, expected usize`). The server turns "
            "integral floats within 64 bits into integers before deserialising (src/http/op.rs); what remains here "
            "is beyond 64 bits (out of range anyway: the field has no `maximum` in the document) or a float that "
            "serde_json's default parser (no `float_roundtrip`) read one ulp off an integer. Fields hit:\n"
        )
        for (label, nf), g in sorted(integral.items()):
            w(f"- {label} `{nf}` ({g.count}): e.g. `{json.dumps(g.extra.get('value'))}` → \"{g.extra.get('message')}\"")
        w("")
    if content_type:
        w("### 1.2 The request `Content-Type` is not checked\n")
        w(
            "The document declares only `application/json` bodies; the server parses the body whatever the header says "
            "(Schemathesis expects 415):\n"
        )
        for (desc, status), g in sorted(content_type.items(), key=str):
            ops = sorted(content_type_ops[(desc, status)])
            w(f"- {desc} → {status} on {len(ops)} operations ({g.count} cases): {', '.join(ops)}")
        w("")
    if image_wide:
        w("### 1.3 The image object (`ImageInput`): the document accepts, the server refuses\n")
        image_schema = doc.deref({"$ref": "#/components/schemas/ImageInput"})
        forms = doc.alternatives(image_schema)
        w(
            "The document's `ImageInput`: "
            + " | ".join(
                "{" + ", ".join(f"{k}: {doc.describe(v)}" for k, v in f.get("properties", {}).items()) + "}"
                + (f" required {f['required']}" if f.get("required") else "")
                for f in forms
            )
            + ". What the server refused of it, on any operation:\n"
        )
        for (nm, status), g in sorted(image_wide.items(), key=lambda kv: -kv[1].count):
            ops = sorted(image_ops[(nm, status)])
            shown = ", ".join(ops[:6]) + (f" and {len(ops) - 6} more" if len(ops) > 6 else "")
            w(f"- {status} \"{nm}\" ({g.count} cases; {shown})")
            w(f"  - e.g. {g.extra.get('op')} field `{g.extra.get('field')}` = `{compact(g.extra.get('value'), 300)}`: \"{g.extra.get('message')}\"")
        w("")

    # 2. Per operation: accepted by the document, refused by the server.
    w("## 2. The document accepts, the server refuses (per operation and field)\n")
    w("Each line: field — what the document says — the server's answer (cases) — example value; then the shortest body.\n")
    by_op = collections.defaultdict(list)
    for (label, nf, status, nm), g in positive.items():
        by_op[label].append((nf, status, nm, g))
    for label in sorted(by_op):
        w(f"### {label}\n")
        for nf, status, nm, g in sorted(by_op[label], key=lambda x: (x[0], x[2])):
            schema = doc.describe(doc.field_schema(label, g.extra.get("field", nf), g.example)) if nf and nf != "body" else "-"
            w(f"- `{nf}` — doc: {schema} — server {status}: \"{nm}\" ({g.count}) — e.g. `{compact(g.extra.get('value'), 200)}` (\"{g.extra.get('message')}\")")
            w(f"  - body: `{compact(g.example)}`")
        w("")

    # 3. Refused by the document, accepted by the server.
    w("## 3. The document refuses, the server accepts (per operation)\n")
    if not negative:
        w("None besides the Content-Type above.\n")
    by_op = collections.defaultdict(list)
    for (label, desc, status), g in negative.items():
        by_op[label].append((desc, status, g))
    for label in sorted(by_op):
        w(f"### {label}\n")
        for desc, status, g in sorted(by_op[label], key=str):
            loc = g.extra.get("location") or ""
            muts = g.extra.get("mutations") or []
            mut = "; ".join(f"{m.get('operator')} at {m.get('schema_pointer') or '/'}" for m in muts)
            w(f"- {desc} ({'schema ' + loc if loc else mut}) → {status} ({g.count})")
            w(f"  - body: `{compact(g.example)}`")
            if status and status >= 300:
                w(f"  - answer: `{g.extra.get('response', '')[:300]}`")
        w("")

    # 4. Everything else.
    w("## 4. Other failed checks\n")
    if not other:
        w("None.\n")
    for (name, label, title, nm), g in sorted(other.items(), key=str):
        e = g.extra
        w(f"- **{name}** {label}: {title} — \"{nm}\" ({g.count})")
        w(f"  - request: {e.get('method')} {e.get('uri')} headers `{json.dumps(e.get('headers'))[:300]}` body `{compact(g.example, 400)}`")
        w(f"  - answer {e.get('status')}: `{(e.get('response') or '')[:300]}`")
        w(f"  - check says: {' / '.join(e.get('message', '').splitlines())[:500]}")
    w("")

    if args.server_log:
        fives = collections.Counter()
        panics = []
        with open(args.server_log, errors="replace") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                except ValueError:
                    continue
                fl = rec.get("fields", {})
                if isinstance(fl.get("status"), int) and fl["status"] >= 500:
                    fives[(fl.get("route"), fl["status"])] += 1
                if "panic" in fl:
                    panics.append(f"{fl.get('route')}: {fl.get('panic')}")
        w("## 5. Server log\n")
        if not fives and not panics:
            w("No 5xx answer and no panic in the server log.\n")
        for (route, st), n in sorted(fives.items(), key=str):
            w(f"- {route}: {n} x {st}")
        for p in panics[:50]:
            w(f"- panic: {p}")
    sys.stdout.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
