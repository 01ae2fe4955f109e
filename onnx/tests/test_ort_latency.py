"""The onnxruntime timing server the Rust `predictor` benchmark interleaves with tract."""

import io
import json
from pathlib import Path

from bvip_models import ort_latency

MODELS = Path(__file__).resolve().parents[1] / "models"


def test_serve_times_each_request_and_names_what_is_wrong_with_a_bad_one():
    requests = "\n".join(
        [
            json.dumps({"model": "hmp_cnn.onnx", "repeats": 5}),
            "not json",
            json.dumps({"model": "no_such.onnx", "repeats": 5}),
            json.dumps({"model": "hmp_cnn.onnx", "repeats": 0}),
            "",
            json.dumps({"model": "hmp_cnn.onnx", "repeats": 3}),
        ]
    )
    out = io.StringIO()
    ort_latency.serve(MODELS, threads=1, stdin=io.StringIO(requests + "\n"), stdout=out)
    replies = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(replies) == 5, replies
    assert len(replies[0]["samples_us"]) == 5 and all(s > 0 for s in replies[0]["samples_us"])
    assert "JSONDecodeError" in replies[1]["error"]
    assert "no_such.onnx" in replies[2]["error"]
    assert "repeats 0" in replies[3]["error"]
    assert len(replies[4]["samples_us"]) == 3


def test_the_one_shot_form_covers_every_fixed_model():
    sessions = ort_latency.Sessions(MODELS, threads=1)
    fixed = sessions.fixed_models()
    assert "hmp_tcn.onnx" in fixed and "rdm_lstm.onnx" in fixed
    assert not any("stream" in n or "batch" in n for n in fixed), fixed
    assert ort_latency.rank([3.0, 1.0, 2.0], 0.5) == 2.0
