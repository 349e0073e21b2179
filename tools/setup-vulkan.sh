#!/usr/bin/env bash
# Make sure a Vulkan driver is present: on a machine without a GPU driver, install Mesa's
# software Vulkan adapter (lavapipe) and the Vulkan loader. Idempotent; uses sudo when not root.
set -euo pipefail
have_icd() {
  local found=""
  for f in /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json /usr/local/share/vulkan/icd.d/*.json; do
    [ -e "$f" ] && found=1
  done
  [ -n "$found" ] && { ldconfig -p 2>/dev/null || true; } | grep -q 'libvulkan.so.1'
}
if have_icd || [ -n "${GATED_SSD_SKIP_SETUP:-}" ]; then
  exit 0
fi
echo "setup: no Vulkan driver found; installing lavapipe (mesa-vulkan-drivers) and the Vulkan loader" >&2
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
have_icd || { echo "setup: Vulkan driver still missing after install" >&2; exit 1; }
