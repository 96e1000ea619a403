"""The default LLM's safetensors cache is converted once, even by processes that start together."""
import multiprocessing as mp
import time


def _fake_convert(out):
    # what the real conversion leaves, slowly enough that a second process would overlap it
    with open(out.parent / "conversions.log", "a") as log:
        log.write("converted\n")
    time.sleep(0.5)
    out.mkdir()
    (out / "config.json").write_text("{}")
    (out / "model.safetensors").write_bytes(b"")


def _ensure(cache: str) -> str:
    import os

    os.environ["LCB_CACHE"] = cache
    from lcb_ros.planner import llm_loading

    llm_loading._convert_default_llm = _fake_convert
    return str(llm_loading.ensure_default_llm_dir())


def test_processes_starting_together_convert_the_default_llm_once(tmp_path):
    with mp.get_context("spawn").Pool(3) as pool:
        dirs = pool.map(_ensure, [str(tmp_path)] * 3)
    assert len(set(dirs)) == 1 and (tmp_path / "smollm2-135m-instruct" / "config.json").is_file()
    assert (tmp_path / "conversions.log").read_text().count("converted") == 1
