#!/usr/bin/env bash
# Install (or update) the REMUS 100 autopilot on a vehicle computer from a checkout of this repository.
#
#   sudo deploy/systemd/install.sh                 # autopilot service
#   sudo deploy/systemd/install.sh --with-sitl     # also the bench SITL vehicle (bench machines only)
#   sudo deploy/systemd/install.sh --rollback      # switch back to the previous release and restart
#   options: --no-start (install and enable, do not (re)start), PYTHON=/usr/bin/python3.11, PREFIX=/opt/remus
#
# Every install is a new release /opt/remus/releases/<version>-<git rev>-<UTC time>/ (a venv built with the
# exact pins in constraints.txt); /opt/remus/current is a symlink to the active one, switched atomically, so
# an update never leaves a half-installed venv behind and a rollback is one symlink. The last 3 releases are kept.
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
PREFIX=${PREFIX:-/opt/remus}
PYTHON=${PYTHON:-python3.11}
KEEP=${KEEP:-3}
WITH_SITL=0
START=1
ROLLBACK=0

for arg in "$@"; do
    case $arg in
        --with-sitl) WITH_SITL=1 ;;
        --no-start) START=0 ;;
        --rollback) ROLLBACK=1 ;;
        -h | --help) sed -n '2,12p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown option $arg" >&2; exit 2 ;;
    esac
done

[[ $(id -u) -eq 0 ]] || { echo "install.sh: run as root" >&2; exit 1; }
units=(remus-autopilot.service)
[[ $WITH_SITL -eq 1 ]] && units+=(remus-sitl.service)

restart() {
    systemctl daemon-reload
    if [[ $START -eq 1 ]]; then
        for u in "${units[@]}"; do
            if systemctl is-enabled --quiet "$u"; then systemctl restart "$u"; fi
        done
    fi
}

if [[ $ROLLBACK -eq 1 ]]; then
    current=$(readlink -f "$PREFIX/current")
    previous=$(find "$PREFIX/releases" -mindepth 1 -maxdepth 1 -type d | sort | grep -v -x -F "$current" | tail -n 1 || true)
    [[ -n $previous ]] || { echo "install.sh: no previous release to roll back to" >&2; exit 1; }
    ln -sfn "$previous" "$PREFIX/current.new" && mv -T "$PREFIX/current.new" "$PREFIX/current"
    # The broken release is moved aside so that the next rollback does not pick it again.
    mv "$current" "$current.bad"
    echo "rolled back: $current -> $previous"
    restart
    exit 0
fi

"$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version' \
    || { echo "install.sh: $PYTHON is not Python 3.11 (set PYTHON=...)" >&2; exit 1; }

version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$REPO/pyproject.toml" | head -n 1)
rev=$(git -C "$REPO" rev-parse --short HEAD 2>/dev/null || echo nogit)
release="$PREFIX/releases/$version-$rev-$(date -u +%Y%m%dT%H%M%SZ)"

echo "installing $REPO into $release"
mkdir -p "$PREFIX/releases"
"$PYTHON" -m venv "$release"
"$release/bin/pip" install --quiet --no-cache-dir --upgrade pip
"$release/bin/pip" install --quiet --no-cache-dir -c "$REPO/constraints.txt" "$REPO"
"$release/bin/python" -m compileall -q "$release/lib" >/dev/null  # the service cannot write .pyc files
mkdir -p "$release/share/deploy"
cp -r "$REPO/deploy/." "$release/share/deploy/"
"$release/bin/autopilot" --help >/dev/null  # smoke test before switching

# configuration: never overwritten, created from the examples on first install
install -d -m 0755 /etc/remus
[[ -e /etc/remus/autopilot.env ]] || install -m 0640 "$REPO/deploy/systemd/autopilot.env.example" /etc/remus/autopilot.env
[[ -e /etc/remus/remus100.toml ]] || install -m 0644 "$REPO/autopilot/data/remus100.toml" /etc/remus/remus100.toml
if [[ $WITH_SITL -eq 1 && ! -e /etc/remus/sitl.env ]]; then
    install -m 0640 "$REPO/deploy/systemd/sitl.env.example" /etc/remus/sitl.env
fi
# The GCS link's MAVLink signing key: a random passphrase line (MAVProxy's `signing key` takes it as typed),
# created once, root-only (the unit passes it to the service as a credential).
if [[ ! -e /etc/remus/signing.key ]]; then
    (umask 077 && head -c 24 /dev/urandom | base64 > /etc/remus/signing.key)
    echo "created /etc/remus/signing.key: give its passphrase to the ground station (MAVProxy: signing key ...)"
fi
chmod 0600 /etc/remus/signing.key
[[ -e /etc/logrotate.d/remus ]] || install -m 0644 "$REPO/deploy/logrotate/remus" /etc/logrotate.d/remus

for u in "${units[@]}"; do
    install -m 0644 "$REPO/deploy/systemd/$u" "/etc/systemd/system/$u"
done
systemd-analyze verify "${units[@]/#//etc/systemd/system/}"

ln -sfn "$release" "$PREFIX/current.new" && mv -T "$PREFIX/current.new" "$PREFIX/current"
systemctl daemon-reload
systemctl enable "${units[@]}"
restart

# keep the newest $KEEP releases (the active one always stays)
active=$(readlink -f "$PREFIX/current")
find "$PREFIX/releases" -mindepth 1 -maxdepth 1 -type d | sort | head -n "-$KEEP" | while read -r old; do
    [[ $old == "$active" ]] || rm -rf "$old"
done
echo "installed $release (active: $PREFIX/current)"
