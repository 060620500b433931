"""Shared helper of the benchmarks: an adapted skill for a task, learned from a few recorded demos.

Grounds ``demos`` demonstrations with privileged perception and the geometric reasoner, builds a
knowledge bank from them and adapts it to one evaluation scene, as `vlmimic evaluate` does. The
skill is cached (JSON) next to the cached demos, so repeated benchmark runs time only what they
measure.
"""

from __future__ import annotations

import json

from demos import CACHE, demo


def skill_for(task_id: str, demos: int = 2, *, fps: float = 15.0, width: int = 160, height: int = 120):
    from vlmimic_pipeline.adaptation.planning import AdaptedSkill, adapt_skill
    from vlmimic_pipeline.evaluation.episodes import evaluation_seeds, observe_scenario
    from vlmimic_pipeline.grounding.observation import PerceptionConfig
    from vlmimic_pipeline.grounding.pipeline import ground, video_knowledge_of
    from vlmimic_pipeline.io.mcap_video import DemoVideo
    from vlmimic_pipeline.reasoning.protocol import make_reasoner
    from vlmimic_pipeline.skills.bank import build_knowledge_bank

    cached = CACHE / "skills" / f"{task_id}-{demos}-{width}x{height}@{fps:g}.json"
    if cached.exists():
        return AdaptedSkill.from_dict(json.loads(cached.read_text()))
    reasoner = make_reasoner("geometric")
    knowledge = []
    for seed in range(1, demos + 1):
        path = demo(task_id, seed, fps=fps, width=width, height=height)
        knowledge.append(video_knowledge_of(ground(DemoVideo(path), PerceptionConfig(), reasoner), path.stem))
    bank = build_knowledge_bank(knowledge, reasoner)
    _, objects, instruction = observe_scenario(task_id, "seen", evaluation_seeds(task_id, "seen", 1)[0])
    skill = adapt_skill(bank, instruction, dict(sorted(objects.items())), reasoner)
    cached.parent.mkdir(parents=True, exist_ok=True)
    cached.write_text(json.dumps(skill.as_dict()))
    return skill
