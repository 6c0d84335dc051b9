#!/usr/bin/env bash
# Installs what flexinv needs from Debian 12 packages (as root). Skips apt when all are present.
set -euo pipefail
PKGS=(build-essential cmake pkg-config git
      libeigen3-dev coinor-libipopt-dev libnlopt-dev libnlopt-cxx-dev libsundials-dev
      libfastrtps-dev libfastcdr-dev fastddsgen fastdds-tools default-jre-headless
      libyaml-cpp-dev nlohmann-json3-dev libcli11-dev libfmt-dev liburdfdom-dev
      libsqlite3-dev libhdf5-dev libmatio-dev libssl-dev
      libgtest-dev libbenchmark-dev python3-scipy
      cyclonedds-dev cyclonedds-tools tcpdump  # tests: another vendor's DDS; the secure wire
      iproute2  # tests: several hosts as network namespaces (scripts/netns-lab)
      nodejs chromium)  # node/npm: uPlot for the HTML report at build time; chromium: its test
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Debian 12's nodejs ships npm separately; some nodejs builds include it.
command -v npm >/dev/null 2>&1 || missing+=(npm)
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PKGS[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get -o DPkg::Lock::Timeout=300 update -q
$SUDO apt-get -o DPkg::Lock::Timeout=300 install -y -q --no-install-recommends "${missing[@]}"
