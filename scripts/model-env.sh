#!/usr/bin/env bash
# Creates .venv-model: PyTorch, the ONNX stack and the transdexnet package (model/), for training,
# exporting and evaluating TransDexNet (docs/TRANSDEXNET.md).
#
# uv (pinned, in a tools venv under .cache/) installs the pinned set of model/requirements.txt with
# --no-deps: pip's HTTP cache stores nothing behind this machine's registry proxy, uv's cache does,
# and uv hardlinks from its cache (.cache/uv, on the same filesystem as the venv), so a rebuilt venv
# costs no download and almost no disk. A stamp over the inputs makes a second run a no-op.
set -euo pipefail
cd "$(dirname "$0")/.."

UV_VERSION=0.13.8
tools=.cache/uv-tools
venv=.venv-model
export UV_CACHE_DIR="$PWD/.cache/uv"
export UV_LINK_MODE=hardlink

fail() { echo "model-env.sh: $*" >&2; exit 1; }

stamp=$venv/.model-env.sha
# model/requirements-dataset.txt: the dataset builder's packages (MuJoCo, the Shadow MJCF), when present.
reqs=(model/requirements.txt)
[ -f model/requirements-dataset.txt ] && reqs+=(model/requirements-dataset.txt)
want=$( { echo "uv $UV_VERSION"; sha256sum "${reqs[@]}" model/pyproject.toml scripts/model-env.sh; } | sha256sum | cut -d' ' -f1)
if [ -x $venv/bin/python ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
  exit 0
fi

if [ "$("$tools/bin/uv" --version 2>/dev/null | cut -d" " -f1-2)" != "uv $UV_VERSION" ]; then
  echo "model-env.sh: installing uv $UV_VERSION into $tools"
  rm -rf "$tools"
  python3 -m venv "$tools" || fail "python3 -m venv $tools failed (is python3-venv installed?)"
  "$tools/bin/pip" install --quiet --disable-pip-version-check "uv==$UV_VERSION" \
    || fail "pip install uv==$UV_VERSION failed (is PyPI reachable?)"
fi
uv=$tools/bin/uv

rm -f "$stamp"
if [ ! -x $venv/bin/python ]; then
  "$uv" venv --quiet --python "$(command -v python3)" $venv || fail "uv venv $venv failed"
fi
echo "model-env.sh: installing ${reqs[*]} into $venv (first run downloads about 2.5 GB)"
# sync: exactly the listed set (no dependency resolution, like --no-deps), and a package dropped from
# the lists is removed from the venv too.
"$uv" pip sync --quiet --python $venv/bin/python "${reqs[@]}" || fail "uv pip sync ${reqs[*]} failed"
"$uv" pip install --quiet --python $venv/bin/python --no-deps --no-build-isolation -e model \
  || fail "installing model/ (transdexnet) editable failed"
$venv/bin/python -c "import torch, onnx, onnxscript, onnxruntime, transdexnet" \
  || fail "$venv does not import torch/onnx/onnxruntime/transdexnet"
echo "$want" > "$stamp"
