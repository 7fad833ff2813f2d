"""twin.can.bench's learner headroom: updates/s available on one core over those needed."""

from agents.config import DDPGConfig
from twin.can import bench
from twin.config import ControlConfig


def test_the_headroom_is_the_updates_available_over_those_the_recipe_needs(monkeypatch):
    timed = []

    def rate(update, n, repeats):
        timed.append(update.__self__.config)
        return 300.0

    monkeypatch.setattr(bench, "best_rate", rate)
    config = DDPGConfig(updates_per_step=4, batch_size=32)
    figures = bench.headroom(config, ControlConfig())
    assert timed == [config]  # the run's own agent configuration is timed
    assert figures == {"available_per_s": 300.0, "needed_per_s": 200.0, "headroom": 1.5}


def test_a_measured_headroom_is_the_ratio_of_its_two_figures(monkeypatch):
    monkeypatch.setattr(bench, "HEADROOM_UPDATES", 20)
    figures = bench.headroom(DDPGConfig(updates_per_step=2), ControlConfig())
    assert figures["needed_per_s"] == 100.0 and figures["available_per_s"] > 0
    assert figures["headroom"] == figures["available_per_s"] / figures["needed_per_s"]


def test_the_bench_prints_the_headroom_of_the_runs_recipe_first(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(bench, "best_rate", lambda update, n, repeats: 330.0)
    measured = []
    monkeypatch.setattr(bench, "measure", lambda *args: measured.append(args[3]) or {"load": 1})
    recipe = tmp_path / "recipe.json"
    recipe.write_text('{"agent": {"updates_per_step": 4, "kappa": 0.1}}')
    bench.main(["--config", str(recipe), "--agent", "kappa=0.2"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == [
        f"recipe {recipe}: the report observation",
        "learner headroom: 1.65 (330 updates/s available on one core / 200 needed: "
        "4 per step at 50 Hz)",
    ]
    assert {(c.updates_per_step, c.kappa) for c in measured} == {(4, 0.2)}
    assert len(measured) == len(bench.SETTINGS) and "  load: 1" in lines


def test_the_bench_measures_the_link_with_the_recipes_observation(monkeypatch):
    """The default recipe's integral observation: nine features, and DspIntegral on the bus."""
    monkeypatch.setattr(bench, "best_rate", lambda update, n, repeats: 330.0)
    measured = []
    monkeypatch.setattr(bench, "measure", lambda *args: measured.append(args[3:]) or {"load": 1})
    bench.main([])
    assert {(agent.obs_dim, control.observation) for agent, control in measured} == {
        (9, "integral")
    }
    assert {control.gamma for _, control in measured} == {agent.gamma for agent, _ in measured}
