"""`calibrate --update-profile`: the file keeps every table and only the comments that
still describe them (each table by the last write that chose it)."""

from prigo_harness.run.guidance_profile import read_guidance_profile, update_guidance_profile, write_guidance_profile


def block(command, *chosen):
    return [f"Guidance profile written by: {command}", f"Rule: the rule of {command}", *(f"{k}: g00{i} setting" for i, k in enumerate(chosen))]


def comments(path):
    return [line[2:] for line in path.read_text().splitlines() if line.startswith("# ")]


def test_an_update_drops_what_it_supersedes_and_keeps_the_rest(tmp_path):
    path = tmp_path / "profile.toml"
    write_guidance_profile(path, {"dp": {"eta": 1.0}, "fp": {"eta": 2.0}}, ["made by hand", *block("first", "dp", "fp")])
    update_guidance_profile(path, {"dp_ddpm": {"eta": 3.0}}, block("second", "dp_ddpm"))
    assert comments(path) == ["made by hand", *block("first", "dp", "fp"), *block("second", "dp_ddpm")]
    # A third write chooses fp again: the first block keeps its dp line only.
    update_guidance_profile(path, {"fp": {"eta": 4.0}}, block("third", "fp"))
    assert comments(path) == ["made by hand", *block("first", "dp"), *block("second", "dp_ddpm"), *block("third", "fp")]
    # A fourth chooses dp and dp_ddpm: the first two blocks describe nothing any more.
    update_guidance_profile(path, {"dp": {"eta": 5.0}, "dp_ddpm": {"eta": 6.0}}, block("fourth", "dp", "dp_ddpm"))
    assert comments(path) == ["made by hand", *block("third", "fp"), *block("fourth", "dp", "dp_ddpm")]
    assert read_guidance_profile(str(path)) == {"dp": {"eta": 5.0}, "fp": {"eta": 4.0}, "dp_ddpm": {"eta": 6.0}}


def test_a_file_already_holding_stale_blocks_is_pruned_too(tmp_path):
    path = tmp_path / "profile.toml"
    write_guidance_profile(path, {"dp": {"eta": 1.0}}, [*block("old", "dp"), *block("new", "dp")])
    update_guidance_profile(path, {"fp": {"eta": 2.0}}, block("fp's", "fp"))
    assert comments(path) == [*block("new", "dp"), *block("fp's", "fp")]
