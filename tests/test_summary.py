"""A sweep's summary (compare/store/summary.py): a rerun that makes the same summary under other run facts leaves
the stored file byte for byte as it is; any other change writes the new summary with this run's facts."""
import json

from compare.store.summary import RUN_FACTS, write_summary


def _summary(wall_s=12.0, machine="host-a", executor="serial, in this process", rows=None):
    meta = {"solver": "ipopt", "versions": {"numpy": "2.4.6"}, "validation": {"ol_tol": 0.01},
            "machine": machine, "cores": 2, "executor": executor, "wall_s": wall_s}
    return {"meta": meta, "rows": rows if rows is not None else [{"id": "rk4", "m_final": 1.6197762, "ol": True}]}


def test_a_rerun_with_other_run_facts_writes_the_same_bytes(tmp_path):
    path = tmp_path / "table1.json"
    write_summary(path, _summary())
    first = path.read_bytes()
    again = _summary(wall_s=4.4, machine="host-b", executor="Dask LocalCluster, 2 worker processes x 1 thread")
    again["meta"]["versions"] = {"numpy": "2.4.6", "qoco": "0.3.2"}
    write_summary(path, again)
    assert path.read_bytes() == first


def test_a_changed_result_is_written_with_this_runs_facts(tmp_path):
    path = tmp_path / "table1.json"
    write_summary(path, _summary())
    write_summary(path, _summary(wall_s=4.4, machine="host-b", rows=[{"id": "rk4", "m_final": 1.6197762, "ol": False}]))
    meta = json.loads(path.read_text())["meta"]
    assert (meta["wall_s"], meta["machine"]) == (4.4, "host-b")
    write_summary(path, {**_summary(wall_s=5.0), "rows": json.loads(path.read_text())["rows"],
                         "meta": {**_summary(wall_s=5.0)["meta"], "validation": {"ol_tol": 0.02}}})
    assert json.loads(path.read_text())["meta"]["wall_s"] == 5.0  # judged under other settings: a new summary


def test_the_run_facts_are_the_machine_and_the_run_not_the_settings():
    assert set(RUN_FACTS) >= {"machine", "cores", "executor", "versions", "wall_s"}
    assert not set(RUN_FACTS) & {"validation", "problem", "options", "command", "config", "solved", "reused"}


def test_no_stored_or_unreadable_summary_is_written_as_given(tmp_path):
    path = tmp_path / "mesh.json"
    path.write_text('{"meta": {"machine": "x"')  # truncated
    write_summary(path, _summary(machine="host-b"))
    assert json.loads(path.read_text())["meta"]["machine"] == "host-b"
    rows_only = tmp_path / "divert.json"  # a summary without meta (divert.json is its rows)
    write_summary(rows_only, [{"site": "D1"}])
    assert json.loads(rows_only.read_text()) == [{"site": "D1"}]
