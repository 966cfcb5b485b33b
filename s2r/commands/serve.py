from __future__ import annotations

ORDER = 66

import argparse

from s2r import cli_checks as ck

port_number = ck.int_range(0, 65535, what="a TCP port")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve", help="serve an exported policy to a robot computer over a websocket",
        description="Serve an exported policy (policy.pt / .pt2 / .onnx with its sidecar) over a websocket "
        "(protocol s2r-serve/1, msgpack payloads). A client (s2r.export.client.PolicyClient on the robot "
        "computer) receives the sidecar on connect, sends camera frames, joint state and the instruction, "
        "and gets the action chunk in robot units. Observations that do not match the sidecar are "
        "answered with an error naming the mismatch. One request runs at a time; Ctrl-C stops the server.")
    p.add_argument("policy", type=ck.existing_file,
                   help="exported policy: policy.pt (TorchScript), policy.pt2 or policy.onnx")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this computer only; 0.0.0.0: every interface)")
    p.add_argument("--port", type=port_number, default=8765, help="TCP port (default 8765; 0: any free port)")
    p.add_argument("--delay-ms", type=ck.non_negative_float, default=0.0, metavar="MS",
                   help="milliseconds added before each reply, to rehearse the robot side against a slower "
                   "link or computer (default 0; the arm's action latency is baked in by `s2r export --latency`)")
    p.add_argument("--threads", type=ck.positive_int, default=None,
                   help="torch intra-op threads for the policy (default: the CPU count, at most 4)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import signal

    from s2r.export.serve import PolicyServer

    server = PolicyServer(args.policy, args.host, args.port, delay_ms=args.delay_ms, threads=args.threads,
                          log=lambda line: print(line, flush=True))
    # Ctrl-C stops the server even when started by a parent that ignores SIGINT (the ignore is
    # inherited across exec, and Python then installs no handler); SIGTERM (a service manager,
    # `kill`) stops it the same way
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    print(f"serving {server.policy.path} ({server.policy.runtime}; robot {server.spec.robot or '?'}, "
          f"{server.spec.describe()}) on {server.url}; Ctrl-C stops", flush=True)
    server.serve_forever()
    print(f"stopped: {server.requests} requests over {server.connections} connections", flush=True)
    return 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
