"""Each concept is defined once (issue 10 section 1): the API and the CLI read the engine's
spec bounds, parsers and sanitisers instead of writing their own copies."""
import pytest

from fraglab.engine.spec import H_BOUND, L_BOUND, SEED_LIMIT, V0_BOUND, RealisationSpec, SpecError


def test_api_request_model_uses_the_spec_bounds():
    from fraglab.service.api import SweepIn
    props = SweepIn.model_json_schema()["properties"]
    v, h = props["velocities"]["items"], props["thicknesses"]["items"]
    assert v["exclusiveMinimum"] == V0_BOUND.lo and v["maximum"] == V0_BOUND.hi
    assert h["minimum"] == H_BOUND.lo and h["maximum"] == H_BOUND.hi
    assert props["seed"]["exclusiveMaximum"] == SEED_LIMIT


@pytest.mark.parametrize("field,value,ok", [
    ("impact.v0", V0_BOUND.hi, True), ("impact.v0", V0_BOUND.lo, False),
    ("impact.v0", V0_BOUND.hi * 1.001, False), ("sample.L", L_BOUND.hi, True),
    ("sample.L", L_BOUND.hi + 1, False), ("sample.L", L_BOUND.lo - 0.5, False),
])
def test_spec_validation_follows_the_bounds(field, value, ok):
    part, name = field.split(".")
    d = {part: {name: value}}
    if part == "sample":
        d["sample"]["H"] = 2.0
    if ok:
        RealisationSpec.from_dict(d)
    else:
        with pytest.raises(SpecError, match=field.replace(".", r"\.")):
            RealisationSpec.from_dict(d)


def test_bound_text_is_the_message_range():
    assert V0_BOUND.text() == "in (0, 5] c" and L_BOUND.text() == "in [2, 200] <d>"
    assert V0_BOUND.text(unit=False) == "in (0, 5]"
