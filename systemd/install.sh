#!/bin/sh
# make install / make uninstall for the vehicle (docs/deploy.md). Run from the source tree:
#   PREFIX=/opt/mower-ctl DESTDIR= PYTHON=/usr/bin/python3 sh systemd/install.sh install|uninstall
#
# Layout (paths below DESTDIR):
#   $PREFIX/venv/                        virtual environment, the project installed non-editable
#   $PREFIX/share/doc/mower-ctl/         deploy.md, operator.md
#   $PREFIX/share/mower-ctl/mosquitto/   examples for the vehicle's MQTT broker (docs/operator.md):
#                                        mower-ctl.conf (a drop-in for /etc/mosquitto/conf.d/),
#                                        mower-ctl.acl (an ACL template, @ROBOT_ID@ to fill in)
#   $PREFIX/share/mower-ctl/manifest     what was installed (read by uninstall)
#   /etc/mower-ctl/*.yaml, scenarios/    configuration; an edited file is never overwritten:
#                                        the shipped one goes next to it as X.dist
#   /etc/mower-ctl/can0.env              CAN bitrate and bus-off recovery (same rule)
#   /etc/systemd/system/                 mower-ctl.service, mower-ctl-can0.service,
#                                        mower-ctl-web.service (the operator's page)
#   /etc/udev/rules.d/99-mower-ctl.rules /dev/gnss, /dev/imu (same rule as the configuration)
#   /usr/lib/sysusers.d/mower-ctl.conf   the user mower
#
# A venv is not relocatable. With DESTDIR empty it is created at its final place. With DESTDIR
# set (packaging, tests) it is created at $DESTDIR$PREFIX/venv and then made to point at $PREFIX:
# the scripts' #! lines, bin/activate* and pyvenv.cfg are rewritten and the bytecode recompiled
# with its final paths. It then runs once the tree is copied to / (or $DESTDIR$PREFIX is mounted at
# $PREFIX); from inside DESTDIR it runs as `$DESTDIR$PREFIX/venv/bin/python -m mower_ctl.cli`.
# The base interpreter ($PYTHON, /usr/bin/python3 by default) must exist at the same path on the
# target, and must not live under /home or /root (the service has ProtectHome=yes).
set -eu
umask 022  # the service (user mower) must read the venv and the configuration

ACTION=${1:?usage: install.sh install|uninstall}
PREFIX=${PREFIX:-/opt/mower-ctl}
DESTDIR=${DESTDIR:-}
PYTHON=${PYTHON:-python3}
SYSCONFDIR=/etc/mower-ctl
UNITDIR=/etc/systemd/system
UDEVDIR=/etc/udev/rules.d
SYSUSERSDIR=/usr/lib/sysusers.d
MANIFEST=$PREFIX/share/mower-ctl/manifest
D=$DESTDIR

say() { printf '%s\n' "$*"; }
sha() { sha256sum "$1" | cut -d' ' -f1; }
OLD=/dev/null  # the previous manifest (a copy), if any
# The hash recorded for a path in the previous manifest, or nothing.
old_hash() { awk -v p="$1" '$1 == "config" && $3 == p { print $2 }' "$OLD"; }

NEW=
record() { printf '%s\n' "$*" >> "$NEW"; }

mkdirs() {  # mkdirs DIR...: create below DESTDIR, record the ones this install created
    for dir in "$@"; do
        missing=
        d=$dir
        while [ "$d" != / ] && [ ! -d "$D$d" ]; do missing="$d $missing"; d=$(dirname "$d"); done
        for m in $missing; do mkdir -p "$D$m"; record "dir - $m"; done
    done
}

put() {  # put SRC DEST MODE: a program file, always replaced
    mkdirs "$(dirname "$2")"
    install -m "$3" "$1" "$D$2"
    record "file - $2"
}

put_config() {  # put_config SRC DEST: never overwrite an edited file
    mkdirs "$(dirname "$2")"
    new=$(sha "$1")
    if [ ! -e "$D$2" ]; then
        install -m 0644 "$1" "$D$2"
        record "config $new $2"
        return
    fi
    cur=$(sha "$D$2")
    prev=$(old_hash "$2")
    if [ "$cur" = "$new" ]; then
        if [ -n "$prev" ]; then record "config $new $2"; fi  # ours and unchanged
        rm -f "$D$2.dist"
    elif [ -n "$prev" ] && [ "$cur" = "$prev" ]; then
        install -m 0644 "$1" "$D$2"  # the previous shipped version, never edited: upgrade it
        record "config $new $2"
        rm -f "$D$2.dist"
    else
        install -m 0644 "$1" "$D$2.dist"
        record "file - $2.dist"
        if [ -n "$prev" ]; then record "config $prev $2"; fi  # ours: kept by uninstall while edited
        say "kept edited $D$2; the shipped version is $D$2.dist"
    fi
}

do_install() {
    [ -f pyproject.toml ] && [ -d systemd ] || { say "run from the source tree"; exit 2; }
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    NEW=$tmp/manifest
    : > "$NEW"
    # The old manifest stays in place until the new one is complete: a failed install can be
    # repeated or uninstalled.
    if [ -f "$D$MANIFEST" ]; then
        OLD=$tmp/manifest.old
        cp "$D$MANIFEST" "$OLD"
    fi
    awk '$1 == "dir" { print $3 }' "$OLD" | while read -r dir; do
        if [ -d "$D$dir" ]; then record "dir - $dir"; fi  # directories created earlier stay ours
    done
    mkdirs "$PREFIX" "$(dirname "$MANIFEST")"

    venv=$PREFIX/venv
    say "venv: $D$venv (python: $PYTHON)"
    if [ -d "$D$venv" ] && ! "$D$venv/bin/python" -c '' 2>/dev/null; then rm -rf "$D$venv"; fi
    "$PYTHON" -m venv "$D$venv"
    rm -rf build  # setuptools would pack stale files from an old build/ into the wheel
    "$D$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-warn-script-location .
    # the commit this copy is built from, for mower-ctl --version (mower_ctl/version.py)
    commit=$(git rev-parse HEAD 2>/dev/null || true)
    if [ -n "$commit" ] && [ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]; then
        commit="$commit+changes"
    fi
    if [ -n "$commit" ]; then
        pkg=$("$D$venv/bin/python" -I -c 'import mower_ctl, os; print(os.path.dirname(mower_ctl.__file__))')
        printf '%s\n' "$commit" > "$pkg/BUILD_COMMIT"
        say "built from commit $commit"
    else
        say "not a git checkout: mower-ctl --version will say the commit is unknown"
    fi
    if [ -n "$D" ]; then
        # point the venv at its final place
        for f in "$D$venv"/bin/* "$D$venv/pyvenv.cfg"; do
            [ -f "$f" ] && [ ! -L "$f" ] && grep -Iq . "$f" 2>/dev/null || continue
            if grep -q "$D$venv" "$f"; then sed -i "s#$D$venv#$venv#g" "$f"; fi
        done
        "$D$venv/bin/python" -m compileall -q -f -j 0 -s "$D" -p / "$D$venv/lib" >/dev/null
    fi
    record "tree - $venv"

    # the installed unit files name $PREFIX
    for u in mower-ctl.service mower-ctl-can0.service mower-ctl-web.service; do
        sed "s#/opt/mower-ctl#$PREFIX#g" "systemd/$u" > "$tmp/$u"
        put "$tmp/$u" "$UNITDIR/$u" 0644
    done
    put systemd/mower-ctl.sysusers "$SYSUSERSDIR/mower-ctl.conf" 0644
    for doc in deploy.md operator.md; do
        put "docs/$doc" "$PREFIX/share/doc/mower-ctl/$doc" 0644
    done
    # examples, not configuration: Mosquitto's own files are the operator's (docs/operator.md)
    for f in mower-ctl.conf mower-ctl.acl; do
        put "systemd/mosquitto/$f" "$PREFIX/share/mower-ctl/mosquitto/$f" 0644
    done
    put_config systemd/99-mower-ctl.rules "$UDEVDIR/99-mower-ctl.rules"
    put_config systemd/can0.env "$SYSCONFDIR/can0.env"
    for f in config/*.yaml; do
        if [ -f "$f" ]; then put_config "$f" "$SYSCONFDIR/${f#config/}"; fi
    done
    for f in config/scenarios/*.yaml; do
        if [ -f "$f" ]; then put_config "$f" "$SYSCONFDIR/scenarios/${f#config/scenarios/}"; fi
    done

    record "file - $MANIFEST"
    install -m 0644 "$NEW" "$D$MANIFEST"
    say "installed; manifest: $D$MANIFEST"

    if [ -z "$D" ]; then
        command -v systemd-sysusers >/dev/null && systemd-sysusers "$SYSUSERSDIR/mower-ctl.conf"
        command -v systemctl >/dev/null && systemctl daemon-reload || true
        command -v udevadm >/dev/null && udevadm control --reload \
            && udevadm trigger --subsystem-match=tty || true
        say "next: edit $SYSCONFDIR/mower.yaml (every CHANGEME: docs/deploy.md step 5;" \
            "mower-ctl check-config --vehicle) and $UDEVDIR/99-mower-ctl.rules," \
            "then: systemctl enable --now mower-ctl.service"
    fi
}

do_uninstall() {
    [ -f "$D$MANIFEST" ] || { say "nothing installed at $D$PREFIX (no $D$MANIFEST)"; exit 0; }
    if [ -z "$D" ] && command -v systemctl >/dev/null; then
        systemctl disable --now mower-ctl.service mower-ctl-can0.service mower-ctl-web.service \
            2>/dev/null || true
    fi
    cp "$D$MANIFEST" "${TMPDIR:-/tmp}/mower-ctl-manifest.$$"
    m=${TMPDIR:-/tmp}/mower-ctl-manifest.$$
    while read -r kind hash path; do
        case $kind in
            file) rm -f "$D$path" ;;
            tree) rm -rf "$D$path" ;;
            config)
                if [ -f "$D$path" ] && [ "$(sha "$D$path")" != "$hash" ]; then
                    say "kept edited $D$path"
                else
                    rm -f "$D$path"
                fi ;;
        esac
    done < "$m"
    # directories last, deepest first, only when empty
    awk '$1 == "dir" { print $3 }' "$m" | sort -r | while read -r dir; do
        rmdir "$D$dir" 2>/dev/null || true
    done
    rm -f "$m"
    if [ -z "$D" ]; then
        command -v systemctl >/dev/null && systemctl daemon-reload || true
        command -v udevadm >/dev/null && udevadm control --reload || true
        say "the user mower is kept (userdel mower to remove it)"
    fi
    say "uninstalled from ${D:-/}"
}

case $ACTION in
    install) do_install ;;
    uninstall) do_uninstall ;;
    *) say "usage: install.sh install|uninstall"; exit 2 ;;
esac
