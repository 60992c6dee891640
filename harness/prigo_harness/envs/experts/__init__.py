"""Privileged-state scripted experts that take over from any state.

An expert reads the true object poses, joint values, contacts and the gripper's actuator
state from the simulator and executes the task's ``plan`` (a list of skills from the suite
file, :mod:`.skills`) as chains of waypoint phases through the OSC_POSE controller
(:mod:`.motion`).

Where it starts is a function of the state, as Meta-World's scripted policies are
functions of the observation (:mod:`.state`): at construction (and again when the running
stage's precondition stops holding, e.g. a carried object slipped out of the hand, or when
the plan ran out without its effects holding) it skips every plan step whose effect
already holds (the suite's success predicates that name the step's object), and goes on
with the first other one from where the hand is: carrying an object the closed hand
holds, turning a knob or sliding a door the fingers grip, pulling a drawer the fingers
hook, pushing a block the hand rests behind, with the amount left of the plan's push,
turn or slide (:class:`~.skills.Skills`). Otherwise the hand first lets go of what it
holds, rises clear and turns back to heading 0 (:meth:`Expert.put_down`,
:meth:`Expert.clear`), and the step starts from its approach.

From a reset state this is the plan from its first phase, with the phases' amounts the
plan's own, so the actions (and the demos) are those of the phase machine started at reset
that the experts were before. A chain's next subtask starts the same way as then: the
oracle ends a subtask mid-skill, and what the hand holds then belongs to the last subtask.

Optional Gaussian noise on the six arm dimensions (never on the gripper, whose changes
are the grasp/release events) makes demonstrations diverse.

Example (an expert stops mid-task; a new one, made on the state it left, finishes it):
    >>> from prigo_harness import envs
    >>> from prigo_harness.envs.experts import Expert
    >>> from prigo_harness.envs.experts.takeover import Resume
    >>> from prigo_harness.rollout import rollout
    >>> env = envs.make("libero_goal", task="put_the_bowl_on_the_plate")
    >>> steps = []
    >>> out = rollout(env, Expert(env.unwrapped), seed=None, init_state=0, max_steps=70, on_step=steps.append)
    >>> expert = Expert(env.unwrapped)
    >>> expert.stage()  # the plan's first step, and the hand holds the bowl: carry it on
    (0, True)
    >>> out = rollout(Resume(env, steps[-1].next_obs, steps[-1].info), expert, seed=None)
    >>> out.success, env.unwrapped.steps  # the whole episode (one expert alone: 127 steps)
    (True, 129)
    >>> env.close()
"""

from .expert import Expert
from .motion import CLOSE, OPEN
from .skills import SKILLS

__all__ = ["CLOSE", "OPEN", "SKILLS", "Expert"]
