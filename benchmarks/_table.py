"""What the benchmark scripts share: the markdown-table formatter and the ``--planner FIELD=VALUE`` parser."""


def planner_overrides(pairs: list[str]) -> dict:
    """``["FIELD=VALUE", …]`` → ``{FIELD: VALUE}``, each value true / false (a bool), else an int, else a float,
    else the word."""
    out = {}
    for kv in pairs:
        k, _, v = kv.partition("=")
        if v.lower() in ("true", "false"):
            out[k] = v.lower() == "true"
            continue
        for kind in (int, float, str):
            try:
                out[k] = kind(v)
                break
            except ValueError:
                continue
    return out


def markdown(rows: list[dict]) -> str:
    """Rows with keys benchmark, value, unit, note (and optionally device) as a markdown table."""
    dev = any("device" in r for r in rows)
    head = "| benchmark | value | unit | note |" + (" device |" if dev else "")
    lines = [head, "|---|---:|---|---|" + ("---|" if dev else "")]
    for r in rows:
        v = r["value"]
        v = f"{v:.3g}" if isinstance(v, float) else v
        lines.append(f"| {r['benchmark']} | {v} | {r['unit']} | {r.get('note', '')} |"
                     + (f" {r.get('device', '')} |" if dev else ""))
    return "\n".join(lines)
