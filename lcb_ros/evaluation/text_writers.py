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


def instruction_line(reply: str) -> str:
    """The instruction a text-writing LLM gave: its reply's first line, without a closing period."""
    return reply.strip().splitlines()[0].strip(" .") if reply.strip() else ""


class FewShotInstructionWriter:
    """The base LLM, unchanged, prompted with the scene to write one robot instruction.

    The system turn and the few-shot turns are the same on every call (209 tokens with SmolLM2's
    chat template, most of each prompt), so they are prefilled once and their KV cache is reused,
    cut back after each call; decoding is greedy, as `model.generate(do_sample=False)` is, and
    stops at the model's end-of-turn ids."""

    def __init__(self, llm: str = "smollm2-135m-instruct", max_new_tokens: int = 24):
        import torch

        from lcb_ros.planner.llm_loading import load_causal_lm

        self.model, self.tokenizer = load_causal_lm(llm, dtype=torch.float32)
        self.model.eval()
        self.max_new_tokens = max_new_tokens
        self.scene = ""
        eos = self.model.generation_config.eos_token_id
        self.stop_ids = set(eos if isinstance(eos, list) else [eos]) - {None}
        self._prefix = None     # (ids, cache) of the fixed turns, made on the first write

    def reset(self, task_info, scene: str = "") -> None:
        self.scene = scene

    @staticmethod
    def fixed_turns() -> list[dict]:
        messages = [{"role": "system", "content": (
            "You translate requests into one short robot instruction of the form "
            "'push the <block> to <target>'. Answer with the instruction only.")}]
        for s, r, answer in FEW_SHOT:
            messages += [{"role": "user", "content": f"Scene: {s}.\nRequest: {r}"},
                         {"role": "assistant", "content": answer}]
        return messages

    def prompt(self, scene: str, request: str) -> list[dict]:
        return self.fixed_turns() + [{"role": "user", "content": f"Scene: {scene}\nRequest: {request}"}]

    def prompt_ids(self, scene: str, request: str) -> list[int]:
        text = self.tokenizer.apply_chat_template(self.prompt(scene, request), tokenize=False,
                                                  add_generation_prompt=True)
        return self.tokenizer(text)["input_ids"]

    def _forward(self, ids: list[int], cache):
        import torch

        past = cache.get_seq_length()
        mask = torch.ones(1, past + len(ids), dtype=torch.long)   # explicit: pad id = end of turn
        positions = torch.arange(past, past + len(ids)).unsqueeze(0)
        out = self.model(input_ids=torch.tensor([ids]), attention_mask=mask, position_ids=positions,
                         cache=cache, use_cache=True)
        return out.logits[0, -1]                                   # (V,) for the next token

    def _greedy_reply(self, ids: list[int]) -> list[int]:
        prefix_ids, cache = self._prefix_cache()
        if ids[:len(prefix_ids)] != prefix_ids:
            # this LLM's chat template renders the fixed turns otherwise when a turn follows them:
            # the whole prompt is prefilled on a cache of its own, as generate would
            from transformers import DynamicCache

            prefix_ids, cache = [], DynamicCache()
        reply: list[int] = []
        try:
            logits = self._forward(ids[len(prefix_ids):], cache)
            while len(reply) < self.max_new_tokens:
                next_id = int(logits.argmax())
                if next_id in self.stop_ids:
                    break
                reply.append(next_id)
                logits = self._forward([next_id], cache)
        finally:
            extra = cache.get_seq_length() - len(prefix_ids)
            if extra > 0:
                cache.crop(-extra)
        return reply

    def _prefix_cache(self):
        if self._prefix is None:
            from transformers import DynamicCache

            text = self.tokenizer.apply_chat_template(self.fixed_turns(), tokenize=False)
            ids = self.tokenizer(text)["input_ids"]
            cache = DynamicCache()
            self._forward(ids, cache)
            self._prefix = (ids, cache)
        return self._prefix

    def write(self, obs, request: str) -> str:
        import torch

        with torch.inference_mode():
            reply = self._greedy_reply(self.prompt_ids(self.scene, request))
        text = self.tokenizer.decode(reply, skip_special_tokens=True)
        return instruction_line(text)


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

        content = request_message(self.family, request, previous_step=self.previous,
                                  sort_previous_step=self.planner.config.sort_previous_step)
        reply = self.planner.plan(obs.rgb, [{"role": "user", "content": content}], mode="full").text
        text = instruction_line(reply)
        self.previous = text or None
        return text
