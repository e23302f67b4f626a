"""`l2s bench stack --url`: the bench measures a stack that is already up (e.g. compose)."""
import socket

import pytest

from l2s.tools.bench_stack import run


def test_a_url_where_no_gateway_answers_is_named_in_the_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]          # closed once the with-block ends: nothing listens
    url = f"http://127.0.0.1:{port}"
    with pytest.raises(RuntimeError, match=f"--url {url}: no gateway answers"):
        run("B125", n=1, latency_runs=1, url=url + "/", progress=lambda m: None)
