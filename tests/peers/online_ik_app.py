"""Runs the public HuMI pipeline's own online-IK app (``src/scripts/online_ik_viewer.py``:
``Recorder``, its loops, handlers and ``ZMQRecorderClient``) against a recorder RPC endpoint,
in that pipeline's own virtualenv. Only the browser is left out: the handlers the buttons call
are called directly, as a click would. viser is bound to 127.0.0.1 (theirs listens on every
interface). Prints one JSON object after ``RESULT``: what the app showed and what the
recorder answered.

    python online_ik_app.py OPENHLM_ROOT ENDPOINT VISER_PORT
"""

import asyncio
import functools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import boundary

root, endpoint, viser_port = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
boundary.add_their_paths(root)

import viser  # noqa: E402

viser.ViserServer = functools.partial(viser.ViserServer, host="127.0.0.1")

import online_ik_viewer as app  # noqa: E402
from ikumi.viser_visualizer import ViserConfig  # noqa: E402


async def wait_for(predicate, seconds: float, what: str) -> None:
    for _ in range(int(seconds / 0.05)):
        if predicate():
            return
        await asyncio.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}")


async def script(rec: "app.Recorder", seen: dict) -> None:
    await wait_for(lambda: hasattr(rec, "_ui_update_task"), 30, "the app's loops")
    tasks = {"ui": rec._ui_update_task, "ik": rec._ik_task, "align": rec._align_task}

    def alive() -> dict:
        return {name: (None if not t.done() else repr(t.exception()) if not t.cancelled()
                       else "cancelled") for name, t in tasks.items()}

    await wait_for(lambda: rec._state == app.RecorderState.READY_TO_RECORD
                   and rec._status_text.value == "Ready to record."
                   and not rec._start_stop_button.disabled, 30, "Ready to record")
    seen["ready"] = {"status": rec._status_text.value,
                     "start_disabled": rec._start_stop_button.disabled,
                     "episodes": rec._episode_counter.value, "tasks": alive()}
    for take in range(2):
        await rec._start_recording()
        await wait_for(lambda: rec._status_text.value.startswith("Recording..."), 10,
                       "the recording status")
        await asyncio.sleep(0.6)
        seen[f"recording_{take}"] = {"status": rec._status_text.value,
                                     "label": rec._start_stop_button.label}
        await rec._stop_recording()
        await asyncio.sleep(0.3)
        seen[f"stopped_{take}"] = {"episodes": rec._episode_counter.value,
                                   "state": rec._state.name, "tasks": alive(),
                                   "info": rec._visualizer._info_text.content}
    seen["peak_last"] = await rec._rpc_client.peak_last()
    # Discard: "Remove Last" opens their modal; its "Yes" runs their delete handler.
    handlers = []
    original = viser.GuiButtonHandle.on_click

    def capture(self, func):
        handlers.append((self.label, func))
        return original(self, func)

    viser.GuiButtonHandle.on_click = capture
    try:
        await rec._remove_last()
    finally:
        viser.GuiButtonHandle.on_click = original
    yes = [f for label, f in handlers if label == "Yes"]
    await yes[0](None)
    await asyncio.sleep(0.3)
    seen["after_discard"] = {"episodes": rec._episode_counter.value,
                             "server_count": await rec._rpc_client.get_num_recorded_episodes(),
                             "info": rec._visualizer._info_text.content,
                             "tasks": alive()}


async def main() -> dict:
    config = app.RecorderConfig(rpc_address=endpoint, rpc_timeout_ms=5000,
                                start_countdown=0.2,
                                viser=ViserConfig(port=viser_port))
    rec = config.create()
    seen: dict = {}

    async def drive() -> None:
        try:
            await script(rec, seen)
        except Exception as exc:  # reported, and the app is shut down
            seen["error"] = repr(exc)
            seen["status_then"] = rec._status_text.value
        finally:
            await wait_for(lambda: hasattr(rec, "_shutdown_event"), 30, "the app")
            rec._shutdown_event.set()

    driver = asyncio.create_task(drive())
    await rec.run()
    await driver
    return seen


print("RESULT", json.dumps(asyncio.run(main()), default=str), flush=True)
