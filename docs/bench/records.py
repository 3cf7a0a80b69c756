"""Reading `ssmg eval --out` folders, shared by the analysis scripts beside it."""
import gzip
import json


def episodes(d):
    """The episode records (one dict per line of episodes.jsonl) of an `ssmg eval --out`
    folder `d` (a pathlib.Path), or of the gzipped copy kept in docs/bench/results/."""
    plain = d / "episodes.jsonl"
    if plain.exists():
        text = plain.read_text()
    else:
        text = gzip.decompress((d / "episodes.jsonl.gz").read_bytes()).decode()
    return [json.loads(line) for line in text.splitlines()]
