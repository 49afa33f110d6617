import json

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from colson.eval.report import ReportError, load_results, write_report  # noqa: E402


def result(method="QSM", policy=None, seed=0, visible=True, human_model="orca", humans=5,
           scenario="circle_crossing", guidance=None, **metrics):
    policy = policy or method.lower().replace("-", "_")
    out = {
        "episodes": 500, "success_rate": 0.9, "collision_rate": 0.1, "human_collision_rate": 0.1,
        "wall_collision_rate": 0.0, "timeout_rate": 0.0, "nav_time": 10.0, "avg_return": 0.5,
        "total_reward": 0.3, "danger_frequency": 0.1, "min_separation": 0.1, "episodes_per_s": 100.0,
    }
    out.update(metrics)
    vis = "visible" if visible else "invisible"
    out["config"] = {
        "policy": policy, "method": method, "seed": seed, "human_model": human_model, "visible": visible,
        "humans": humans, "scenario": scenario, "guidance": guidance, "episodes": 500, "first_case": 0,
        "command": f"colson eval --policy {policy} --seed {seed} --{vis} --humans {humans} --scenario {scenario}",
    }
    return out


def dump(directory, name, obj):
    directory.mkdir(parents=True, exist_ok=True)
    (directory / name).write_text(json.dumps(obj))


@pytest.fixture
def results_dir(tmp_path):
    d = tmp_path / "results"
    dump(d, "orca_vis.json", result("ORCA (for reference)", policy="orca", seed=None, success_rate=1.0,
                                    collision_rate=0.0, nav_time=10.02, avg_return=0.542))
    dump(d, "orca_invis.json", result("ORCA (for reference)", policy="orca", seed=None, visible=False,
                                      success_rate=0.428, collision_rate=0.568, nav_time=10.93, avg_return=0.081))
    dump(d, "qsm_s0.json", result("QSM", seed=0, success_rate=0.98, collision_rate=0.02, nav_time=8.6,
                                  avg_return=0.646))
    dump(d, "qsm_s1.json", result("QSM", seed=1, success_rate=0.96, collision_rate=0.04, nav_time=8.8,
                                  avg_return=0.648))
    dump(d, "qsm_inv_s0.json", result("QSM", seed=0, visible=False, success_rate=0.97))
    dump(d, "bc_s0.json", result("BC", seed=0, success_rate=0.77, collision_rate=0.23))
    return d


def test_table_one_has_mean_and_std_over_seeds(results_dir, tmp_path):
    out = tmp_path / "out"
    written = write_report(results_dir, out)
    assert out / "table1_orca_circle.md" in written and out / "table1_orca_circle.tex" in written
    assert not (out / "table2_sf_circle.md").exists()  # no social-force runs
    md = (out / "table1_orca_circle.md").read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| ")}
    assert list(rows)[1:] == ["ORCA (for reference)", "BC", "QSM"]  # the paper's row order
    # QSM visible over seeds 0 and 1: success 97 ± 1, collision 3 ± 1, time 8.70 ± 0.10, return 0.647 ± 0.001;
    # the best non-reference means are bold.
    assert "**97.00 ± 1.00**" in rows["QSM"] and "**3.00 ± 1.00**" in rows["QSM"]
    assert "**8.70 ± 0.10**" in rows["QSM"] and "**0.647 ± 0.001**" in rows["QSM"]
    assert "100.00 ± 0.00" in rows["ORCA (for reference)"] and "**" not in rows["ORCA (for reference)"]
    assert "42.80 ± 0.00" in rows["ORCA (for reference)"] and "0.081 ± 0.000" in rows["ORCA (for reference)"]
    assert rows["BC"].count("–") == 4  # BC has no invisible run
    assert "colson eval --policy qsm --seed 1 --visible" in md
    assert "QSM, visible: seeds 0, 1 (cases 0..499)" in md

    tex = (out / "table1_orca_circle.tex").read_text()
    assert r"\begin{tabular}{lccccccccc}" in tex
    assert r"$ \mathbf{97.00} \pm \mathbf{1.00} $" in tex
    assert r"ORCA (for reference) & $ 100.00 \pm 0.00 $" in tex
    assert "colson eval --policy orca --seed None --invisible" in tex
    report = (out / "report.md").read_text()
    assert "Table I:" in report and written[-1] == out / "report.md"


def test_default_output_directory(results_dir):
    written = write_report(results_dir)
    assert all(p.parent == results_dir / "report" and p.stat().st_size > 0 for p in written)


def test_tables_three_and_four(tmp_path):
    d = tmp_path / "r"
    for seed in (0, 1):
        dump(d, f"wall_off_{seed}.json", result("QSM-A", seed=seed, scenario="corridor", humans=3,
                                                success_rate=0.006, collision_rate=0.994, human_collision_rate=0.0,
                                                wall_collision_rate=0.994, avg_return=-0.226))
        dump(d, f"wall_on_{seed}.json", result("QSM-A", seed=seed, scenario="corridor", humans=3, guidance="wall",
                                               success_rate=0.972, collision_rate=0.028,
                                               human_collision_rate=0.028, wall_collision_rate=0.0,
                                               avg_return=0.640))
        dump(d, f"comp_off_{seed}.json", result("QSM-A", seed=seed, scenario="companion",
                                                frechet_distance=2.0 + 0.1 * seed))
        dump(d, f"comp_on_{seed}.json", result("QSM-A", seed=seed, scenario="companion", guidance="companion",
                                               frechet_distance=1.2))
    written = write_report(d, tmp_path / "out")
    names = {p.name for p in written}
    assert {"table3_corridor.md", "table3_corridor.tex", "table4_companion.md", "table4_companion.tex"} <= names
    assert "table1_orca_circle.md" not in names
    t3 = (tmp_path / "out" / "table3_corridor.md").read_text()
    assert "Col-P [%]" in t3 and "Col-W [%]" in t3
    line_off = next(li for li in t3.splitlines() if li.startswith("| w/o guidance"))
    line_on = next(li for li in t3.splitlines() if li.startswith("| w/ guidance"))
    assert "0.60 ± 0.00" in line_off and "**99.40 ± 0.00**" not in line_off
    assert "**97.20 ± 0.00**" in line_on and "**0.00 ± 0.00**" in line_on
    t4 = (tmp_path / "out" / "table4_companion.md").read_text()
    assert "FD [m]" in t4
    assert "2.05 ± 0.05" in t4 and "**1.20 ± 0.00**" in t4
    assert r"\begin{tabular}{lccccc}" in (tmp_path / "out" / "table4_companion.tex").read_text()


def test_composed_guidance_table(tmp_path):
    d = tmp_path / "r"
    rows = {None: (0.07, 0.93, 2.4), "wall:300": (0.97, 0.016, 1.9), "wall:300 companion:50": (0.94, 0.0, 1.43)}
    for i, (guidance, (success, col_w, fd)) in enumerate(rows.items()):
        dump(d, f"{i}.json", result("QSM-A", seed=21, scenario="corridor_companion", humans=4, guidance=guidance,
                                    success_rate=success, wall_collision_rate=col_w, frechet_distance=fd))
    written = {p.name for p in write_report(d, tmp_path / "out")}
    assert {"composed_guidance.md", "composed_guidance.tex"} <= written and "table3_corridor.md" not in written
    md = (tmp_path / "out" / "composed_guidance.md").read_text()
    line = next(li for li in md.splitlines() if li.startswith("| w/ guidance (wall:300 companion:50)"))
    assert "Col-W [%]" in md and "FD [m]" in md and "**0.00 ± 0.00**" in line and "**1.43 ± 0.00**" in line


def test_a_best_of_n_guided_run_is_a_row_of_its_own(tmp_path):
    d = tmp_path / "r"
    for name, samples, fd in (("one", None, 1.5), ("four", 4, 1.4), ("one_again", 1, 1.5)):
        obj = result("QSM-A", seed=21, scenario="companion", guidance="companion:60", frechet_distance=fd)
        if samples is not None:
            obj["config"]["guidance_samples"] = samples
        obj["config"]["eval_seed"] = 1 if name == "one_again" else 0
        dump(d, f"{name}.json", obj)
    dump(d, "off.json", result("QSM-A", seed=21, scenario="companion", frechet_distance=2.4))
    write_report(d, tmp_path / "out")
    md = (tmp_path / "out" / "table4_companion.md").read_text()
    rows = [li for li in md.splitlines() if li.startswith("| w/")]
    assert len(rows) == 3  # w/o; companion:60 (1 and absent: one row, its sampling seeds pooled); best-of-4
    assert any(li.startswith("| w/ guidance (companion:60 best-of-4)") and "**1.40" in li for li in rows)
    assert any(li.startswith("| w/ guidance (companion:60) ") and "1.50" in li for li in rows)


def test_success_figure_and_training_curves(tmp_path):
    d = tmp_path / "r"
    for method in ("QSM", "DIPO"):
        for humans, sr in ((5, 0.98), (10, 0.9), (15, 0.8), (20, 0.7)):
            for seed in (0, 1):
                for visible in (True, False):
                    dump(d, f"{method}_{humans}_{seed}_{visible}.json",
                         result(method, seed=seed, humans=humans, visible=visible,
                                success_rate=sr - (0 if method == "QSM" else 0.2) - 0.02 * seed - 0.1 * (not visible)))
    (d / "qsm_train.csv").write_text("episode,success_rate,loss\n0,0.1,1\n1000,,0.5\n2000,0.6,0.3\n3000,0.9,0.2\n")
    (d / "notes.csv").write_text("a,b\n1,2\n")  # not a training log: ignored
    written = write_report(d, tmp_path / "out")
    names = {p.name for p in written}
    for stem in ("fig_success_vs_humans_orca", "training_curves"):
        for suffix in (".png", ".svg"):
            assert stem + suffix in names
            assert (tmp_path / "out" / (stem + suffix)).stat().st_size > 1000
    assert "fig_success_vs_humans_sf.png" not in names
    report = (tmp_path / "out" / "report.md").read_text()
    assert "![fig_success_vs_humans_orca](fig_success_vs_humans_orca.png)" in report
    # the same results give the same files, byte for byte (no date, fixed SVG ids)
    again = write_report(d, tmp_path / "again")
    assert [p.name for p in again] == [p.name for p in written]
    for a, b in zip(written, again):
        assert a.read_bytes() == b.read_bytes(), a.name


# --- malformed directories -----------------------------------------------------------------------------------


def test_missing_and_empty_directories(tmp_path):
    with pytest.raises(ReportError, match="does not exist"):
        write_report(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no \\*.json"):
        write_report(tmp_path / "empty")
    (tmp_path / "afile").write_text("")
    with pytest.raises(ReportError, match="afile: is a file, not a folder of results"):
        write_report(tmp_path / "afile")


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda o: o.pop("success_rate"), "missing required key.*success_rate"),
        (lambda o: o["config"].pop("command"), "config is missing key.*command"),
        (lambda o: o.update(success_rate="0.9"), "'success_rate' must be a fraction"),
        (lambda o: o.update(collision_rate=12.0), "'collision_rate' must be a fraction"),
        (lambda o: o.update(nav_time=[1]), "'nav_time' must be a number"),
        (lambda o: o.update(episodes=True), "'episodes' must be an integer"),
        (lambda o: o.update(config=[1]), "'config' must be an object"),
        (lambda o: o["config"].update(visible="yes"), "config 'visible' must be true or false"),
        (lambda o: o["config"].update(human_model="rvo2"), "config 'human_model' must be one of orca, sf"),
        (lambda o: o["config"].update(seed=1.5), "config 'seed' must be an integer or null"),
        (lambda o: o["config"].update(humans=-1), "config 'humans' must be an integer >= 0"),
        (lambda o: o["config"].update(guidance_samples=0), "config 'guidance_samples' must be an integer >= 1"),
    ],
)
def test_bad_keys_and_types_name_the_file(tmp_path, mutate, message):
    obj = result()
    mutate(obj)
    dump(tmp_path, "good.json", result(seed=7))
    dump(tmp_path, "bad.json", obj)
    with pytest.raises(ReportError, match=message) as err:
        write_report(tmp_path)
    assert "bad.json" in str(err.value)


def test_invalid_json_and_non_object(tmp_path):
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ReportError, match="broken.json: not a readable JSON"):
        load_results(tmp_path)
    (tmp_path / "broken.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match="broken.json: expected one JSON object"):
        load_results(tmp_path)


def test_duplicate_seed_in_one_cell(tmp_path):
    dump(tmp_path, "a.json", result(seed=3))
    dump(tmp_path, "b.json", result(seed=3, success_rate=0.5))
    with pytest.raises(ReportError, match="a.json and .*b.json are both QSM \\(visible\\), seed 3"):
        write_report(tmp_path)


def test_sampling_repeats_of_a_seed_are_pooled_before_the_spread_over_seeds(tmp_path):
    def run(seed, eval_seed, success, time, episodes=500):
        r = result("QSM-A", seed=seed, success_rate=success, collision_rate=1 - success,
                   human_collision_rate=1 - success, nav_time=time, episodes=episodes)
        r["config"].update(eval_seed=eval_seed, episodes=episodes)
        r["config"]["command"] += f" --sampling {eval_seed}"
        return r

    # Seed 1 sampled twice (the second on 100 cases, no success, so its time counts for nothing), seed 2 once.
    dump(tmp_path, "s1e0.json", run(1, 0, 0.9, 10.0))
    dump(tmp_path, "s1e1.json", run(1, 1, 0.0, None, episodes=100))
    dump(tmp_path, "s2e0.json", run(2, 0, 0.6, 12.0))
    write_report(tmp_path)
    t1 = (tmp_path / "report" / "table1_orca_circle.md").read_text()
    # seed 1: success (0.9 * 500 + 0 * 100) / 600 = 75%, time 10.0; seed 2: 60%, 12.0 -> 67.50 ± 7.50, 11.00 ± 1.00
    assert "| 67.50 ± 7.50 |" in t1 and "| 11.00 ± 1.00 |" in t1
    assert "QSM-A, visible: seeds 1, 2, sampling seeds 0, 1 pooled" in t1
    assert t1.count("--sampling") == 3  # every run's command is listed
    dump(tmp_path, "dup.json", run(2, 0, 0.7, 12.0))
    with pytest.raises(ReportError, match="are both QSM-A \\(visible\\), seed 2, sampling seed 0"):
        write_report(tmp_path)


def test_nothing_to_report(tmp_path):
    dump(tmp_path, "sq.json", result(scenario="square_crossing"))
    with pytest.raises(ReportError, match="no result fills a table or figure"):
        write_report(tmp_path)
    assert not (tmp_path / "report").exists()  # nothing written, no empty folder left behind


def test_bad_training_log(tmp_path):
    dump(tmp_path, "r.json", result())
    (tmp_path / "train.csv").write_text("episode,loss\n1,0.5\n")
    with pytest.raises(ReportError, match="train.csv: training log has an episode column but no success-rate"):
        write_report(tmp_path)
    (tmp_path / "train.csv").write_text("episode,success_rate\n1,85\n")
    with pytest.raises(ReportError, match="train.csv, line 2: success rate must be a fraction"):
        write_report(tmp_path)
    (tmp_path / "train.csv").write_text("episode,success_rate\n1,abc\n")
    with pytest.raises(ReportError, match="train.csv, line 2: non-numeric"):
        write_report(tmp_path)


def test_time_without_any_success_is_not_a_time(tmp_path):
    d = tmp_path / "r"
    dump(d, "off.json", result("QSM-A", scenario="corridor", humans=3, success_rate=0.0, collision_rate=1.0,
                               wall_collision_rate=1.0, nav_time=30.0))
    dump(d, "on.json", result("QSM-A", scenario="corridor", humans=3, guidance="wall", success_rate=0.0,
                              collision_rate=1.0, wall_collision_rate=1.0, nav_time=30.0))
    dump(d, "on_s1.json", result("QSM-A", seed=1, scenario="corridor", humans=3, guidance="wall",
                                 success_rate=0.5, nav_time=9.0))
    write_report(d, tmp_path / "out")
    t3 = (tmp_path / "out" / "table3_corridor.md").read_text()
    line_off = next(li for li in t3.splitlines() if li.startswith("| w/o guidance"))
    line_on = next(li for li in t3.splitlines() if li.startswith("| w/ guidance"))
    assert "n/a" in line_off and "30.00" not in line_off
    assert "9.00 ± 0.00 (1 of 2 seeds)" in line_on  # the seed without successes does not enter the mean
    assert "(1 of 2 seeds)" in (tmp_path / "out" / "table3_corridor.tex").read_text()
    assert "seeds)" not in line_off


@pytest.mark.parametrize("n", [3, 10, 12, 20])
def test_each_method_of_a_figure_gets_its_own_colour(n):
    from matplotlib.colors import to_rgba

    from colson.eval.report import _method_colour

    assert len({to_rgba(_method_colour(k, n)) for k in range(n)}) == n
