#!/usr/bin/env python3
"""An independent MCP client for `roep mcp`: the `mcp` package from PyPI (scripts/requirements.txt)
drives roep's robot as any agent framework would, and checks what comes back.

    mcp_client.py stdio ROEP VIEWS TRACES   starts `ROEP mcp` itself and talks over its stdio
    mcp_client.py http URL                  talks to a running `roep mcp --http` at URL
    mcp_client.py estop ROEP DOMAIN         `ROEP mcp --robot ros2`: look, rotate, look, then, once
                                            stdin says the e-stop is engaged, calls that are refused
    mcp_client.py confirm ROEP VIEWS PROMPTS  `ROEP mcp --confirm` on a pseudo-terminal of its own,
                                            where an operator answers yes, no, yes

Each check prints one JSON line {"check": NAME, "ok": BOOL, "detail": ...}; the exit status is 0
only when every check passed. Driven by tests/cli/mcp.rs.
"""

import base64
import json
import os
import pty
import select
import struct
import sys
import time
import urllib.error
import urllib.request

import anyio
import jsonschema
from mcp.client import Client
from mcp.client.stdio import StdioServerParameters
from mcp.shared.exceptions import MCPError

INVALID_PARAMS = -32602
TOOLS = {"ask", "look", "rotate", "status", "reset"}
FAILED = []


def check(name, ok, **detail):
    print(json.dumps({"check": name, "ok": bool(ok), "detail": detail}, default=str), flush=True)
    if not ok:
        FAILED.append(name)


def text_of(result):
    return " ".join(c.text for c in result.content if c.type == "text")


def images_of(result):
    return [base64.b64decode(c.data) for c in result.content if c.type == "image" and c.mime_type == "image/png"]


def png_size(data):
    """(width, height) of a PNG, from its IHDR chunk; None when it is not a PNG."""
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


async def tool(client, name, args):
    """A call that must succeed: its structured content (the client validated it against the
    tool's output schema already)."""
    r = await client.call_tool(name, args)
    if r.is_error:
        raise AssertionError(f"{name}({args}) failed: {text_of(r)}")
    return r, r.structured_content


async def protocol_error(client, name, args):
    """The JSON-RPC error code of a call that must be rejected, or what came instead."""
    try:
        r = await client.call_tool(name, args)
    except MCPError as e:
        return e.code, e.message
    return None, f"accepted: is_error={r.is_error} {text_of(r)[:200]}"


async def tools_listed(client):
    listed = (await client.list_tools()).tools
    names = {t.name for t in listed}
    schemas_ok = True
    for t in listed:
        for schema in (t.input_schema, t.output_schema):
            try:
                jsonschema.Draft202012Validator.check_schema(schema)
            except Exception as e:  # noqa: BLE001 - any invalid schema fails the check
                schemas_ok = False
                print(f"{t.name}: {e}", file=sys.stderr)
        schemas_ok &= t.input_schema.get("type") == "object" and t.input_schema.get("additionalProperties") is False
    rotate = next((t for t in listed if t.name == "rotate"), None)
    directions = rotate and rotate.input_schema["properties"]["direction"]
    check("tools_listed", names == TOOLS and schemas_ok, names=sorted(names), rotate_direction=directions)


async def run_stdio(roep, views, traces):
    args = ["mcp", "--policy", "ideal", "--detector", "gt", "--views", views, "--traces", traces]
    server = StdioServerParameters(command=roep, args=args, env=dict(os.environ))
    t0 = time.monotonic()
    async with Client(server, read_timeout_seconds=40) as client:
        check("connected", True, protocol=client.protocol_version, seconds=round(time.monotonic() - t0, 2))
        await tools_listed(client)

        _, s = await tool(client, "reset", {"scenario": "table_a1_2"})
        check("reset_scenario", "eraser" in s["scene"] and s["pose"] == 0 and s["moves_left"] == 6, result=s)

        r, s = await tool(client, "look", {})
        labels = [d["label"] for d in s["detections"]]
        pngs = images_of(r)
        boxes_ok = all(d["bbox"]["x0"] < d["bbox"]["x1"] and d["bbox"]["y0"] < d["bbox"]["y1"] for d in s["detections"])
        check(
            "look_start",
            "laptop" in labels and "eraser" not in labels and len(pngs) == 1 and png_size(pngs[0]) == (256, 256) and boxes_ok,
            labels=labels,
            description=s["description"],
            image=png_size(pngs[0]) if pngs else None,
        )

        _, s = await tool(client, "rotate", {"direction": "right"})
        check("rotate_right", s["moves"] == 1 and s["moves_left"] == 5 and s["pose"] != 0, result=s)

        r, s = await tool(client, "look", {})
        labels = [d["label"] for d in s["detections"]]
        check("look_sees_eraser", "eraser" in labels and "eraser" in s["description"], labels=labels, description=s["description"])

        progress = []

        async def on_progress(value, total, message):
            progress.append((value, total, message))

        r = await client.call_tool("ask", {"question": "Is there an eraser on the table?"}, progress_callback=on_progress)
        if r.is_error:
            raise AssertionError(f"ask failed: {text_of(r)}")
        s = r.structured_content
        pngs = images_of(r)
        # A notification per view and per move, numbered 1, 2, ... before the result came.
        views_and_moves = len(s["views"]) + s["moves"]
        check(
            "ask_progress",
            [p[0] for p in progress] == list(range(1, views_and_moves + 1))
            and all(p[1] == 13 for p in progress)
            and progress[0][2].startswith("view from pose")
            and any(p[2].startswith("rotate_") for p in progress),
            progress=progress,
        )
        check(
            "ask",
            s["answer"] == "yes" and s["policy"] == "ideal" and s["moves"] >= 1 and s["reasoning"] and len(pngs) == len(s["views"]) >= 2,
            answer=s["answer"],
            moves=s["moves"],
            actions=s["actions"],
            reasoning=s["reasoning"][:200],
            images=len(pngs),
        )

        resources = {str(r.uri) for r in (await client.list_resources()).resources}
        scenario = (await client.read_resource("roep://scenarios/table_a1_2")).contents[0].text
        trace = json.loads((await client.read_resource("roep://trace/last")).contents[0].text)
        check(
            "resources",
            {"roep://scenarios/table_a1_2", "roep://trace/last"} <= resources
            and 'name = "eraser"' in scenario
            and trace["agent"]["answer"] is True
            and [c["tool"] for c in trace["calls"]] == ["ask"],
            resources=sorted(resources),
            trace_calls=[c["tool"] for c in trace["calls"]],
        )

        malformed = [
            ("rotate", {"direction": "up"}),
            ("rotate", {}),
            ("rotate", {"direction": "left", "speed": 3}),
            ("look", {"x": 1}),
            ("ask", {"question": "x" * 1000}),
            ("ask", {"question": 42}),
            ("reset", {"scenario": "../../etc/passwd"}),
            ("reset", {"scenario": "table_a1_2", "seed": 1}),
            ("reset", {"seed": -1}),
        ]
        codes = [(n, a if len(json.dumps(a)) < 80 else "(long)", *(await protocol_error(client, n, a))) for n, a in malformed]
        check("malformed_arguments", all(c[2] == INVALID_PARAMS for c in codes), codes=codes)

        code, message = await protocol_error(client, "fly", {"to": "the moon"})
        check("unknown_tool", code == INVALID_PARAMS and "unknown tool" in message, code=code, message=message)

        r = await client.call_tool("ask", {"question": "What colour is the mug?"})
        check("unanswerable_question", r.is_error and "only answer whether" in text_of(r), text=text_of(r))

        await tool(client, "reset", {"scenario": "table_a1_2"})
        moves = []
        for _ in range(6):
            _, s = await tool(client, "rotate", {"direction": "left"})
            moves.append(s["moves"])
        r = await client.call_tool("rotate", {"direction": "left"})
        _, status = await tool(client, "status", {})
        check(
            "seventh_rotation_refused",
            moves == [1, 2, 3, 4, 5, 6] and r.is_error and "no moves left" in text_of(r) and status["moves_left"] == 0,
            moves=moves,
            seventh=text_of(r),
            status=status,
        )

        _, s = await tool(client, "reset", {"seed": 3, "level": "L3"})
        _, status = await tool(client, "status", {})
        check("alive_after_errors", status["moves"] == 0 and status["episode"] == s["episode"] and "L3" in status["scene"], status=status)


async def run_http(url):
    t0 = time.monotonic()
    async with Client(url, read_timeout_seconds=40) as client:
        check("http_connected", True, protocol=client.protocol_version, seconds=round(time.monotonic() - t0, 2))
        await tools_listed(client)
        _, s = await tool(client, "reset", {"scenario": "table_a1_2"})
        r, s = await tool(client, "look", {})
        _, rot = await tool(client, "rotate", {"direction": "right"})
        r2, s2 = await tool(client, "look", {})
        check(
            "http_look_rotate_look",
            "eraser" not in [d["label"] for d in s["detections"]] and "eraser" in [d["label"] for d in s2["detections"]] and len(images_of(r2)) == 1,
            first=s["description"],
            second=s2["description"],
            rotate=rot,
        )
        code, _ = await protocol_error(client, "rotate", {"direction": "sideways"})
        check("http_malformed_arguments", code == INVALID_PARAMS, code=code)
    # The handshake era too: a client that only speaks `initialize` (2025-11-25 and before).
    async with Client(url, mode="legacy", read_timeout_seconds=40) as client:
        _, status = await tool(client, "status", {})
        check("http_legacy_client", status["moves"] == 1 and client.protocol_version != "2026-07-28", protocol=client.protocol_version, status=status)
    other = url.rsplit("/", 1)[0] + "/other"
    try:
        urllib.request.urlopen(other, timeout=5)
        code = 200
    except urllib.error.HTTPError as e:
        code = e.code
    check("http_other_path_not_found", code == 404, url=other, code=code)
    # A web page's request carries its Origin; no page may drive the robot.
    body = json.dumps({"jsonrpc": "2.0", "id": 1, "method": "tools/call", "params": {"name": "rotate", "arguments": {"direction": "left"}}})
    page = urllib.request.Request(
        url,
        data=body.encode(),
        headers={"Content-Type": "application/json", "Accept": "application/json, text/event-stream", "Origin": "http://evil.example"},
    )
    try:
        urllib.request.urlopen(page, timeout=5)
        code = 200
    except urllib.error.HTTPError as e:
        code = e.code
    check("http_browser_origin_refused", code == 403, code=code)


async def run_estop(roep, domain):
    args = ["mcp", "--robot", "ros2", "--domain-id", str(domain), "--policy", "ideal"]
    env = dict(os.environ, RUST_LOG="warn,rustdds=off")
    env.pop("ROS_DOMAIN_ID", None)
    server = StdioServerParameters(command=roep, args=args, env=env)
    async with Client(server, read_timeout_seconds=40) as client:
        _, status = await tool(client, "status", {})
        _, s = await tool(client, "look", {})
        labels = [d["label"] for d in s["detections"]]
        check("ros2_look", status["robot"] == "ros2" and status["estop"] is False and "laptop" in labels, labels=labels, status=status)
        # One move for real: the locomotion controller drives the simulated base over /cmd_vel.
        _, rot = await tool(client, "rotate", {"direction": "right"})
        _, s = await tool(client, "look", {})
        labels = [d["label"] for d in s["detections"]]
        check("ros2_rotate_then_look", rot["moves"] == 1 and rot["seconds"] > 0 and "eraser" in labels, rotate=rot, labels=labels)
        print(json.dumps({"waiting": "estop"}), flush=True)
        line = await anyio.to_thread.run_sync(sys.stdin.readline)
        deadline = time.monotonic() + 15
        while True:
            _, status = await tool(client, "status", {})
            if status["estop"] or time.monotonic() > deadline:
                break
            await anyio.sleep(0.2)
        check("ros2_estop_seen", line.strip() == "engaged" and status["estop"] is True, status=status)
        refused = {}
        for name, a in [("look", {}), ("rotate", {"direction": "right"}), ("ask", {"question": "Is there an eraser on the table?"}), ("reset", {})]:
            r = await client.call_tool(name, a)
            refused[name] = (r.is_error, text_of(r))
        check("ros2_calls_refused_during_estop", all(e and "emergency stop" in t for e, t in refused.values()), refused=refused)
        _, status = await tool(client, "status", {})
        check("ros2_alive_after_estop", status["moves"] == 1 and status["estop"] is True, status=status)


async def run_confirm(roep, views, prompts):
    """`roep mcp --confirm` asks on /dev/tty: `operator` below gives it a terminal of its own."""
    roep_args = ["mcp", "--confirm", "--policy", "ideal", "--detector", "gt", "--motion", "teleport", "--views", views]
    server = StdioServerParameters(command=sys.executable, args=[__file__, "operator", prompts, roep, *roep_args], env=dict(os.environ))
    async with Client(server, read_timeout_seconds=40) as client:
        await tool(client, "reset", {"scenario": "table_a1_2"})
        yes = await client.call_tool("rotate", {"direction": "right"})
        no = await client.call_tool("rotate", {"direction": "left"})
        _, status = await tool(client, "status", {})
        check(
            "confirm_yes_moves_no_refuses",
            not yes.is_error and no.is_error and "no yes on roep's terminal" in text_of(no) and status["moves"] == 1 and status["confirm"],
            yes=text_of(yes)[:120],
            no=text_of(no),
            status=status,
        )
        _, s = await tool(client, "ask", {"question": "Is there an eraser on the table?"})
        check("confirm_agent_moves_too", s["answer"] == "yes" and s["moves"] == 1, answer=s["answer"], moves=s["moves"])
    with open(prompts) as f:
        asked = f.read().splitlines()
    check(
        "confirm_prompts_on_the_terminal",
        len(asked) == 3 and "rotate_right from pose 0 (move 1 of 6)" in asked[0] and "rotate_left from pose 1" in asked[1] and "the agent's move 1" in asked[2],
        prompts=asked,
    )


def operator(prompts, argv):
    """Runs `argv` with a pseudo-terminal as its controlling terminal (its /dev/tty), stdin and
    stdout left as they are (the MCP pipes), and answers each prompt there: yes, no, yes.
    Every prompt seen is written to `prompts`, one a line."""
    master, slave = pty.openpty()
    pid = os.fork()
    if pid == 0:
        os.setsid()
        # Opened by a session leader with no terminal, the pty becomes its controlling terminal.
        os.close(os.open(os.ttyname(slave), os.O_RDWR))
        os.close(master)
        os.execv(argv[0], argv)
    os.close(slave)
    answers = iter(["yes", "no", "yes"])
    seen, buf = [], b""
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        ready, _, _ = select.select([master], [], [], 0.1)
        if not ready:
            continue
        try:
            buf += os.read(master, 4096)
        except OSError:
            continue
        while b"Type yes to move" in buf:
            prompt, _, buf = buf.partition(b"Type yes to move")
            seen.append(prompt.decode(errors="replace").strip().splitlines()[-1])
            with open(prompts, "w") as f:
                f.write("\n".join(seen) + "\n")
            os.write(master, (next(answers, "no") + "\n").encode())
    sys.exit(os.waitstatus_to_exitcode(status))


def main():
    mode = sys.argv[1] if len(sys.argv) > 1 else ""
    if mode == "operator":
        operator(sys.argv[2], sys.argv[3:])
    try:
        if mode == "stdio" and len(sys.argv) == 5:
            anyio.run(run_stdio, *sys.argv[2:5])
        elif mode == "http" and len(sys.argv) == 3:
            anyio.run(run_http, sys.argv[2])
        elif mode == "estop" and len(sys.argv) == 4:
            anyio.run(run_estop, sys.argv[2], int(sys.argv[3]))
        elif mode == "confirm" and len(sys.argv) == 5:
            anyio.run(run_confirm, *sys.argv[2:5])
        else:
            print(__doc__, file=sys.stderr)
            sys.exit(2)
    except Exception as e:  # noqa: BLE001 - a client that dies is a failed check, with why
        check("client_finished", False, error=repr(e))
    sys.exit(1 if FAILED else 0)


if __name__ == "__main__":
    main()
