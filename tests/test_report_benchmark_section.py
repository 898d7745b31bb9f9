"""The report's chamber-benchmark section scores the committed case log, and says so when it is missing."""

from __future__ import annotations

import json

from verify.report import ReportContext
from tests.bench_rows import bench_row
from verify.sections import s66_diagnosis_benchmark as section


def test_section_scores_the_committed_log(tmp_path, monkeypatch):
    rows = [bench_row("air_leak", 1, footprint_rel_noise=0.3), bench_row("air_leak", 2, footprint_rel_noise=0.2),
            bench_row("orifice_law", 3, "none", footprint_rel_noise=0.02, footprint_enlarged=True),
            bench_row("none", 4), bench_row("none", 5, "sensor_lag")]
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "2 per family", "commit": "abc1234",
                                                       "date": "2026-12-14", "machine": "2 cores"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    out = tmp_path / "report"
    out.mkdir()
    ctx = ReportContext(out_dir=out)
    html = section.build(ctx)
    assert "abc1234" in html and "5 cases" in html
    assert "<td>0.667</td>" in html and "<td>no</td>" in html  # 2 of 3 effect cases: below the 0.90 goal
    assert "<td>2/2</td>" in html and "<td>0/1</td>" in html  # named first: air_leak, orifice_law
    assert "<td>0/2</td>" in html and "<td>1/1</td>" in html  # enlarged by the synth's footprint floor
    assert "1/2" in html and "sensor_lag" in html  # the no-effect case that was not answered none
    assert "<td>0.208-0.939</td>" in html  # 2 of 3 named: its Wilson interval beside the figure
    assert "Replicate on fresh seeds" not in html  # none committed here
    assert ctx.figures == ["fig_diag_chamber_benchmark.png"] and (out / ctx.figures[0]).stat().st_size > 1000


def test_section_says_when_there_is_no_committed_run(tmp_path, monkeypatch):
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    assert "No committed benchmark run" in section.build(ReportContext(out_dir=tmp_path))


def test_section_gives_each_miss_its_visible_footprint_and_the_curve_of_it(tmp_path, monkeypatch):
    rows = [bench_row("air_leak", 1, footprint_visible_rel_noise=3.6),
            bench_row("orifice_law", 2, "none", footprint_visible_rel_noise=0.13,
                      footprint_visible_locked_rel_noise=0.021),
            bench_row("gas_polytropic", 3, "none", footprint_visible_rel_noise=0.05), bench_row("none", 4)]
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    ctx = ReportContext(out_dir=tmp_path)
    html = section.build(ctx)
    assert "<td>none (0.13/0.021)</td>" in html and "<td>none (0.05)</td>" in html  # a row without the second
    assert "0-0.05: 0/0; 0.05-0.1: 0/1; 0.1-0.2: 0/1; 0.2-0.5: 0/0; &gt;= 0.5: 1/1." in html
    assert len(ctx.figures) == 1


def test_section_scores_a_committed_replicate_beside_the_benchmark(tmp_path, monkeypatch):
    rows = [bench_row("air_leak", 1), bench_row("none", 2)]
    for name in ("chamber", "chamber_replicate"):
        (tmp_path / f"{name}.json").write_text(json.dumps({"setup": f"{name} setup", "commit": f"{name}-c",
                                                            "date": "d", "machine": "m"}))
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    rep = [bench_row("air_leak", 30000), bench_row("orifice_law", 30100, "none"), bench_row("none", 31500)]
    (tmp_path / "chamber_replicate.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rep))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "Replicate on fresh seeds" in html and "chamber_replicate-c" in html
    # 1 of 2 effect cases (Wilson 0.09-0.91), 1 of 1 without an effect (0.21-1.00)
    assert "named first in 1/2 (95 % interval 0.09-0.91)" in html
    assert "answered <code>none</code> in 1/1 (95 % interval 0.21-1.00)" in html
    assert "Missed: orifice_law 30100 as none." in html
    # pooled: 2 of 3 effect cases (air_leak twice, orifice_law missed), 2 of 2 without an effect
    assert "Pooled with the benchmark: 2/3 (95 % interval 0.21-0.94) and 2/2 (95 % interval 0.34-1.00)." in html
    # a second replicate: its own paragraph, and the pooled figure moves to it, over all three samples
    (tmp_path / "chamber_replicate2.json").write_text(json.dumps({"setup": "second setup", "commit": "c2",
                                                                 "date": "d", "machine": "m"}))
    two = [bench_row("supply_droop", 40000), bench_row("none", 41500, "orifice_law")]
    (tmp_path / "chamber_replicate2.jsonl").write_text("".join(json.dumps(r) + "\n" for r in two))
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "Second replicate on fresh seeds" in html and "second setup" in html
    assert "named first in 1/1 (95 % interval 0.21-1.00), recordings without an effect answered <code>none</code> " \
           "in 0/1 (95 % interval 0.00-0.79). Missed: none." in html
    assert html.count("Pooled with") == 1
    assert "Pooled with the benchmark and the other replicate: 3/4 (95 % interval 0.30-0.95) and 2/3" in html
    # a third: the pooled figure moves to it, over all four samples
    (tmp_path / "chamber_replicate3.json").write_text(json.dumps({"setup": "third setup", "commit": "c3",
                                                                 "date": "d", "machine": "m"}))
    (tmp_path / "chamber_replicate3.jsonl").write_text(json.dumps(bench_row("air_leak", 50000, "trapped_air")) + "\n")
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "Third replicate on fresh seeds" in html and "third setup" in html and "Missed: air_leak 50000 as " \
        "trapped_air." in html
    assert html.count("Pooled with") == 1
    assert "Pooled with the benchmark and the other replicates: 3/5 (95 % interval 0.23-0.88) and 2/3" in html


def test_section_pairs_the_pump_experiment_with_the_committed_rows(tmp_path, monkeypatch):
    rows = [bench_row("air_leak", 1), bench_row("gas_polytropic", 2, "none"), bench_row("none", 3)]
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    assert "fitted half-sine" not in section.build(ReportContext(out_dir=tmp_path))  # no experiment committed
    exp = [bench_row("air_leak", 1, "valve_asymmetry", pump_input={"used": True}),
           bench_row("gas_polytropic", 2, pump_input={"used": True}), bench_row("none", 3, pump_input={"used": False})]
    (tmp_path / "chamber_pump_input.jsonl").write_text("".join(json.dumps(r) + "\n" for r in exp))
    (tmp_path / "chamber_pump_input.json").write_text(json.dumps({"setup": "pump setup", "commit": "p-c",
                                                                   "date": "d", "note": "a note"}))
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "pump setup" in html and "p-c" in html and "a note" in html
    # the same 2 effect cases right once either way, but not the same one
    assert ("benchmark (3 cases, the fit used on 2): right family named first 0.500 -&gt; 0.500, no effect "
            "answered none 1.000 -&gt; 1.000; first names changed: air_leak 1 air_leak -&gt; valve_asymmetry, "
            "gas_polytropic 2 none -&gt; gas_polytropic") in html
    assert "replicate (" not in html  # no replicate rows committed here


def _write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_section_shows_what_using_the_set_point_beats_changed(tmp_path, monkeypatch):
    now = [bench_row("supply_droop", 1), bench_row("orifice_law", 2, "none"), bench_row("none", 3)]
    before = [bench_row("supply_droop", 1, "none"), bench_row("orifice_law", 2, "none"), bench_row("none", 3)]
    _write(tmp_path / "chamber.jsonl", now)
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    assert "set-point change</strong>" not in section.build(ReportContext(out_dir=tmp_path))  # nothing kept
    _write(tmp_path / "chamber_skip_setpoint.jsonl", before)
    _write(tmp_path / "chamber_bic_required.jsonl", now)  # the run after it (session 16's), kept in session 17
    html = section.build(ReportContext(out_dir=tmp_path))
    assert ("benchmark (3 cases): right family named first 0.000 -&gt; 0.500, no effect answered none 1.000 -&gt; "
            "1.000, parameters within 20 % - -&gt; 1.000; first names changed: supply_droop 1 none -&gt; "
            "supply_droop") in html
    # the pump experiment was run against the earlier rows, so it is paired with them: it changed nothing there
    _write(tmp_path / "chamber_pump_input.jsonl", [dict(r, pump_input={"used": True}) for r in before])
    (tmp_path / "chamber_pump_input.json").write_text(json.dumps({"setup": "p", "commit": "p-c", "date": "d"}))
    html = section.build(ReportContext(out_dir=tmp_path))
    assert ("benchmark (3 cases, the fit used on 3): right family named first 0.000 -&gt; 0.000, no effect answered "
            "none 1.000 -&gt; 1.000; first names changed: none") in html
    assert "The rows it was run against (those of its day, before the set-point beats were used)" in html


def test_each_kept_change_is_paired_with_the_run_after_it(tmp_path, monkeypatch):
    """HISTORY is a chain: the set-point runs are paired with the kept session-16 runs once those are kept, and
    those with the committed rows; a change whose later run is missing shows nothing."""
    oldest = [bench_row("supply_droop", 1, "none"), bench_row("gas_polytropic", 2, "none"), bench_row("none", 3)]
    middle = [bench_row("supply_droop", 1), bench_row("gas_polytropic", 2, "none"), bench_row("none", 3)]
    now = [bench_row("supply_droop", 1), bench_row("gas_polytropic", 2), bench_row("none", 3, "orifice_law")]
    _write(tmp_path / "chamber.jsonl", now)
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    _write(tmp_path / "chamber_skip_setpoint.jsonl", oldest)
    _write(tmp_path / "chamber_replicate_bic_required.jsonl", middle)  # a replicate kept, its later run missing
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "set-point change</strong>" not in html and "test alone</strong>" not in html
    _write(tmp_path / "chamber_bic_required.jsonl", middle)
    html = section.build(ReportContext(out_dir=tmp_path))
    assert ("set-point change</strong> are replayed and used since session 16; before, they were left out. The same "
            "recordings, with them left out -&gt; used: benchmark (3 cases): right family named first 0.000 -&gt; "
            "0.500") in html and "supply_droop 1 none -&gt; supply_droop." in html
    assert ("The held-out test alone</strong> names a family since session 17") in html
    assert ("benchmark (3 cases): right family named first 0.500 -&gt; 1.000, no effect answered none 1.000 -&gt; "
            "0.000") in html
    assert "first names changed: gas_polytropic 2 none -&gt; gas_polytropic, none 3 none -&gt; orifice_law." in html


def test_section_pairs_the_beat_floor_experiment_with_each_committed_sample(tmp_path, monkeypatch):
    bench = [bench_row("orifice_law", 1, "none", footprint_rel_noise_refit=0.2),
             bench_row("series_resistance", 2, footprint_rel_noise_refit=0.3), bench_row("none", 3)]
    rep = [bench_row("orifice_law", 30, "none", footprint_rel_noise_refit=0.25), bench_row("none", 31)]
    _write(tmp_path / "chamber.jsonl", bench)
    _write(tmp_path / "chamber_replicate.jsonl", rep)
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    assert "beat from its start" not in section.build(ReportContext(out_dir=tmp_path))  # nothing committed
    exp = [bench_row("orifice_law", 1, footprint_rel_noise_refit=2.1, reused=False),
           bench_row("series_resistance", 2, footprint_rel_noise_refit=0.5, reused=False),
           dict(bench_row("none", 3), reused=True)]
    exp_rep = [bench_row("orifice_law", 30, footprint_rel_noise_refit=1.3, reused=False),
               dict(bench_row("none", 31), reused=True)]
    _write(tmp_path / "chamber_beat_floor.jsonl", exp)
    _write(tmp_path / "chamber_replicate_beat_floor.jsonl", exp_rep)
    (tmp_path / "chamber_beat_floor.json").write_text(json.dumps({"setup": "bf setup", "commit": "bf-c",
                                                                   "date": "d", "note": "bf note"}))
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "bf setup" in html and "bf-c" in html and "bf note" in html
    assert ("benchmark (3 cases, 2 re-sized): right family named first 0.500 -&gt; 1.000, no effect answered none "
            "1.000 -&gt; 1.000") in html and "first names changed: orifice_law 1 none -&gt; orifice_law;" in html
    assert "replicate (2 cases, 1 re-sized): right family named first 0.000 -&gt; 1.000" in html
    assert "second replicate (" not in html  # none committed here
    # pooled over both samples: 1 of 3 effect cases right -> 3 of 3
    assert ("the right family named first: 1/3 (95 % interval 0.06-0.79) -&gt; 3/3 (95 % interval 0.44-1.00)."
            in html)
    # the re-sized records a closed-loop recalibration leaves above the noise, smallest first
    assert ("Of the 3 re-sized records, 2 leave more than the noise after a closed-loop recalibration (the "
            "synth&#x27;s refit, 1.30-2.10 x noise: orifice_law 30, orifice_law 1).") in html


def test_section_states_the_later_steps_thresholds_and_scores_committed_pairs(tmp_path, monkeypatch):
    """The forward search past its first step: the later thresholds, the one-effect records still named with
    more than one family, and the two-effect cases of a committed chamber_pairs log."""
    from verify.benchmarks import chamber_pairs as cp
    import verify.diagnose.engine as engine

    rows = [bench_row("air_leak", 1), bench_row("series_resistance", 2), bench_row("none", 3)]
    rows[1]["effects"] = ["series_resistance", "sensor_gain_offset"]
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    truth = {"seed": 70000, "effects": ["air_leak", "trapped_air"], "sized": [True, True],
             "planted": [{"effect": "air_leak", "parameters": {"leak_C_m3_per_s_Pa": 1e-10}, "size_rel_noise": 0.5},
                         {"effect": "trapped_air", "parameters": {"V_b0_m3": 1e-6}, "size_rel_noise": 0.4}]}
    pair = cp.pair_row(truth, "air_leak", ["air_leak", "channel_skew"], {}, [], 30.0, 60.0)
    (tmp_path / "chamber_pairs.jsonl").write_text(json.dumps(pair) + "\n")
    (tmp_path / "chamber_pairs.json").write_text(json.dumps({"setup": "1 pair", "commit": "p1", "date": "d2"}))
    thr = {"heldout_improvement": 0.05, "heldout_improvement_alone": 0.3, "heldout_improvement_later": 0.2,
           "heldout_improvement_alone_later": 0.45, "how_later": "calibrated so", "unexplained_chi2": 3.0}
    monkeypatch.setattr(engine, "load_threshold", lambda nominal: thr)
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "20.0 % (and 45.0 % for the held-out test alone), where the first name needs 5.0 % (and 30.0 %)" in html
    assert "calibrated so" in html and "more than one family: 1 of 2 (series_resistance 2 as series_resistance + " \
        "sensor_gain_offset)" in html
    assert "run on commit p1, d2" in html and "both planted families named in 0/1" in html
    assert "air_leak + trapped_air (seed 70000): air_leak + channel_skew" in html
    assert "cases with a name that was not planted 1/1" in html


def test_section_states_how_often_the_committed_bounds_held_the_truth(tmp_path, monkeypatch):
    """A committed chamber_limits log: its named intervals, its bounds on the missed families and its no-effect
    two-sided bounds, each with the cases where they did not hold."""
    rows = [bench_row("air_leak", 1), bench_row("none", 2)]
    (tmp_path / "chamber.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "chamber.json").write_text(json.dumps({"setup": "s", "commit": "c", "date": "d", "machine": "m"}))
    named = {"kind": "named", "holds": True}
    miss = {"kind": "bound_step1", "holds": False}
    none = {"kind": "none", "two_sided": 3, "hold_zero": 2, "miss_zero": ["sensor_gain_offset[w_mm].gain"]}
    lim = [dict(bench_row("air_leak", 1), statement=named, reproduced=True),
           dict(bench_row("orifice_law", 3, "none"), statement=miss, reproduced=True),
           dict(bench_row("none", 2), statement=none, reproduced=False)]
    (tmp_path / "chamber_limits.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lim))
    (tmp_path / "chamber_limits.json").write_text(json.dumps({"setup": "3 cases", "commit": "l1", "date": "d3"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    html = section.build(ReportContext(out_dir=tmp_path))
    assert "run on commit l1, d3; 2/3 cases gave their committed first name again" in html
    assert "interval held the truth in 1/1." in html
    assert "inside the stated bound in 0/1; not: orifice_law 3." in html
    assert "held 0 in 2/3; not: sensor_gain_offset[w_mm].gain." in html


def test_section_leads_with_the_pooled_figures_and_folds_the_run_history(tmp_path, monkeypatch):
    """The section opens with the family figure on the benchmark and pooled against the goal, what the pooled
    misses were answered, and one table row per sample; how each sample was run sits behind a <details>."""
    bench = [bench_row("air_leak", 1), bench_row("orifice_law", 2, "none"), bench_row("none", 3)]
    rep = [bench_row("air_leak", 30000), bench_row("orifice_law", 30100, "none"),
           bench_row("sensor_lag", 30200, "channel_skew", ranking=[
               {"key": "channel_skew[p_air_mmHg]", "significant": True, "aliases": ["sensor_lag[p_air_mmHg]"]},
               {"key": "sensor_lag[p_air_mmHg]", "significant": True, "aliases": ["channel_skew[p_air_mmHg]"]}]),
           bench_row("none", 31500, "orifice_law")]
    _write(tmp_path / "chamber.jsonl", bench)
    _write(tmp_path / "chamber_replicate.jsonl", rep)
    for name in ("chamber", "chamber_replicate"):
        (tmp_path / f"{name}.json").write_text(json.dumps({"setup": f"{name} setup", "commit": f"{name}-c",
                                                            "date": "d", "machine": "m", "note": f"{name} note"}))
    monkeypatch.setattr(section, "RESULTS", tmp_path)
    html = section.build(ReportContext(out_dir=tmp_path))
    lead = html[:html.index("<table>")]
    # 1 of 2 on the benchmark; 2 of 5 pooled; three misses, two answered none (orifice_law twice), one another
    assert "named first in 1/2 (95 % interval 0.09-0.91) of the benchmark's effect recordings" in lead
    assert "2/5 (95 % interval 0.12-0.77) over all 2 committed samples pooled: the goal of 0.90 is not met" in lead
    assert "Of the 3 misses pooled, 2 were answered <code>none</code> (orifice_law 2), 1 another family and 0" in lead
    # the one named another family is reported tied with the planted one: 3 of 5 with the ties counted
    assert "In 1 of the 1, the planted family is reported tied with the one named" in lead
    assert "in the answer in 3/5 (95 % interval 0.23-0.88). The goal counts the first name only." in lead
    # with no tie among the misses the sentence is left out
    rep[2]["ranking"] = None
    _write(tmp_path / "chamber_replicate.jsonl", rep)
    untied = section.build(ReportContext(out_dir=tmp_path))
    assert "1 another family and 0 <code>unexplained</code>.</p>" in untied and "reported tied" not in untied
    # the goals on the benchmark and pooled: none-accuracy 1/1 there, 1/2 pooled
    assert "<td>chamber_none_accuracy</td><td>&gt;= 0.90</td><td>1.000</td>" in html
    assert "<td>0.500</td><td>0.095-0.905</td><td>no</td>" in html
    assert ("<td>replicate 1</td><td>30000</td><td>chamber_replicate-c, d</td><td>1/3 (0.06-0.79)</td>"
            "<td>0/1 (0.00-0.79)</td><td>1/1</td><td>orifice_law 30100: none, sensor_lag 30200: channel_skew</td>"
            in html)
    assert "<td>orifice_law</td><td>0/1</td><td>0/2</td>" in html  # the benchmark's count, then the pooled one
    # the replicate's own paragraph and both run notes are folded, after the figures
    folded = html[html.index("<details><summary>How each sample was run"):]
    assert "Replicate on fresh seeds" in folded and "chamber note" in folded and "chamber_replicate note" in folded
    assert "chamber_replicate note" not in html[:html.index("<details>")]
