"""Instruction writers for the two language baselines (the LLM's output is text, not a latent)."""
from __future__ import annotations

# Few-shot examples for the frozen LLM: a scene, a request, and the instruction the policy was
# trained on. They use the simulator's own phrasing so the baseline is not handicapped by style.
FEW_SHOT = (
    ("the red moon is at the top left; the blue cube is at the center",
     "Can you control the robot to push the red moon to the blue cube?",
     "push the red moon to the blue cube"),
    ("the green star is at the bottom right; the yellow pentagon is at the top",
     "Please move the green star to the top right corner.",
     "move the green star to the top right corner"),
    ("the blue moon is at the center left; the red pentagon is at the center",
     "There is a block that is closest to the center left. Push that block to the other block of "
     "the same color.",
     "push the blue moon to the blue cube"),
)


class FewShotInstructionWriter:
    """The base LLM, unchanged, prompted with the scene to write one robot instruction."""

    def __init__(self, llm: str = "smollm2-135m-instruct", max_new_tokens: int = 24):
        import torch

        from lcb_ros.planner.llm_loading import load_causal_lm

        self.model, self.tokenizer = load_causal_lm(llm, dtype=torch.float32)
        self.model.eval()
        self.max_new_tokens = max_new_tokens
        self.scene = ""

    def reset(self, task_info, scene: str = "") -> None:
        self.scene = scene

    def prompt(self, scene: str, request: str) -> list[dict]:
        messages = [{"role": "system", "content": (
            "You translate requests into one short robot instruction of the form "
            "'push the <block> to <target>'. Answer with the instruction only.")}]
        for s, r, answer in FEW_SHOT:
            messages += [{"role": "user", "content": f"Scene: {s}.\nRequest: {r}"},
                         {"role": "assistant", "content": answer}]
        messages.append({"role": "user", "content": f"Scene: {scene}\nRequest: {request}"})
        return messages

    def write(self, obs, request: str) -> str:
        import torch

        text = self.tokenizer.apply_chat_template(self.prompt(self.scene, request), tokenize=False,
                                                  add_generation_prompt=True)
        enc = self.tokenizer(text, return_tensors="pt")
        with torch.no_grad():
            out = self.model.generate(**enc, max_new_tokens=self.max_new_tokens, do_sample=False,
                                      pad_token_id=self.tokenizer.pad_token_id)
        reply = self.tokenizer.decode(out[0, enc["input_ids"].shape[1]:], skip_special_tokens=True)
        return reply.strip().splitlines()[0].strip(" .") if reply.strip() else ""


class LanguagePlannerWriter:
    """The planner fine-tuned (`lcb train language-planner`) to reply with the exact instruction."""

    def __init__(self, planner):
        self.planner = planner
        self.family, self.previous = None, None

    @classmethod
    def from_pretrained(cls, directory) -> "LanguagePlannerWriter":
        from lcb_ros.planner import Planner

        return cls(Planner.from_pretrained(directory))

    def reset(self, task_info, scene: str = "") -> None:
        self.family, self.previous = task_info.family, None

    def write(self, obs, request: str) -> str:
        """The user turn is LCB's (`chat_data.request_message`, the one both trainers build), with
        the previous instruction as the previous step of long-horizon and reasoning requests."""
        from lcb_ros.chat_data import request_message

        content = request_message(self.family, request, previous_step=self.previous)
        reply = self.planner.plan(obs.rgb, [{"role": "user", "content": content}], mode="full").text
        text = reply.strip().splitlines()[0].strip(" .") if reply.strip() else ""
        self.previous = text or None
        return text
