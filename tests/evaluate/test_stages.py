from uivnav.evaluate.stages import Stage, is_current, run_stages


def test_stages_skip_when_current_and_rerun_on_change(tmp_path):
    calls = []

    def make(name):
        def run(folder):
            calls.append(name)
            (folder / "out.txt").write_text(name)
            return {"n": len(calls)}

        return run

    a = Stage("a", make("a"), {"size": 1})
    b = Stage("b", make("b"), {"k": 2}, deps=("a",))
    run_stages([a, b], tmp_path, log=lambda m: None)
    assert calls == ["a", "b"]
    run_stages([a, b], tmp_path, log=lambda m: None)
    assert calls == ["a", "b"]  # both current: skipped
    a2 = Stage("a", make("a"), {"size": 2})
    assert not is_current(a2, tmp_path)
    run_stages([a2, b], tmp_path, log=lambda m: None)
    assert calls == ["a", "b", "a", "b"]  # a changed, so b (downstream) reran too


def test_interrupted_stage_reruns(tmp_path):
    calls = []

    def boom(folder):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("killed")
        return {}

    s = Stage("s", boom)
    try:
        run_stages([s], tmp_path, log=lambda m: None)
    except RuntimeError:
        pass
    assert not is_current(s, tmp_path)
    run_stages([s], tmp_path, log=lambda m: None)
    assert is_current(s, tmp_path) and len(calls) == 2


def test_changed_inputs_never_resume_on_stale_files(tmp_path):
    seen = []

    def run(folder):
        seen.append(sorted(p.name for p in folder.iterdir()))
        (folder / "checkpoint.pt").write_text("x")

    run_stages([Stage("s", run, {"v": 1})], tmp_path, log=lambda m: None)
    run_stages([Stage("s", run, {"v": 2})], tmp_path, log=lambda m: None)
    assert seen == [["stage.started"], ["stage.started"]]  # the old checkpoint was wiped
