"""Prints, as one JSON object, what launch/sff_twin.launch.py declares and the command line it
builds, without a ROS installation: the file is parsed with `ast`; only its ARGUMENTS table
and its pure `twin_command` function are executed (the launch imports are not).

    launch_command.py FILE [name:=value ...]    (launch arguments, as `ros2 launch` takes them)
"""

import ast
import json
import sys


def main():
    path, overrides = sys.argv[1], sys.argv[2:]
    tree = ast.parse(open(path).read(), filename=path)
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assigns = [n for n in tree.body if isinstance(n, ast.Assign)
               and any(isinstance(t, ast.Name) and t.id == "ARGUMENTS" for t in n.targets)]
    imports = sorted({a.name for n in tree.body if isinstance(n, ast.ImportFrom)
                      for a in n.names})
    pure = ast.Module(body=assigns + [funcs["twin_command"]], type_ignores=[])
    scope = {}
    exec(compile(pure, path, "exec"), scope)
    values = {k: d for k, (d, _) in scope["ARGUMENTS"].items()}
    for o in overrides:
        k, v = o.split(":=", 1)
        if k not in values:
            raise SystemExit(f"unknown launch argument {k!r}: allowed {sorted(values)}")
        values[k] = v
    print(json.dumps({
        "functions": sorted(funcs),
        "imports": imports,
        "arguments": sorted(values),
        "command": scope["twin_command"](**values),
    }))


if __name__ == "__main__":
    main()
