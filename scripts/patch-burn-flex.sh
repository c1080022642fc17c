#!/usr/bin/env bash
# Makes patches/burn-flex/: the registry's burn-flex 0.22.1, its checksum checked, with
# patches/burn-flex.diff applied (patches/PATCH.md says what the diff changes and why it cannot
# live in the `kernels` crate). The workspace's `[patch.crates-io]` builds against it, so run
# this once after cloning and after every change to the diff; it does nothing when the folder
# is already the one this diff makes.
#
#   bash scripts/patch-burn-flex.sh           # make or check patches/burn-flex/
#   bash scripts/patch-burn-flex.sh --check   # only check that the diff applies to the pinned crate
#
# The crate comes from cargo's download cache, or, where it is not there, from the registry
# through `cargo fetch` (so a mirror or source replacement configured for cargo is used).
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=0.22.1
# The registry's checksum of burn-flex-0.22.1.crate (crates.io index, `cksum`).
SHA256=7e05d08ef48d738fadf13f8689b634f8b396d5a8cbb27d0a87f61e163d241846
DIFF=patches/burn-flex.diff
DEST=patches/burn-flex
CHECK_ONLY=0
[ "${1:-}" = "--check" ] && CHECK_ONLY=1

stamp_line="burn-flex $VERSION $SHA256 diff $(sha256sum "$DIFF" | cut -d' ' -f1)"
if [ "$CHECK_ONLY" = 0 ] && [ -f "$DEST/.patched-from" ] && [ "$(cat "$DEST/.patched-from")" = "$stamp_line" ]; then
  echo "patches/burn-flex: up to date (burn-flex $VERSION + $DIFF)"
  exit 0
fi

cargo_home="${CARGO_HOME:-$HOME/.cargo}"
find_crate() {
  # No cache folder yet (a fresh cargo) is not an error: the crate is fetched below.
  if [ -d "$cargo_home/registry/cache" ]; then
    find "$cargo_home/registry/cache" -name "burn-flex-$VERSION.crate" | head -n 1
  fi
}
crate="$(find_crate)"
if [ -z "$crate" ]; then
  echo "patches/burn-flex: fetching burn-flex $VERSION from the registry"
  fetch_dir="$(mktemp -d)"
  trap 'rm -rf "$fetch_dir"' EXIT
  mkdir -p "$fetch_dir/src"
  : >"$fetch_dir/src/lib.rs"
  cat >"$fetch_dir/Cargo.toml" <<EOF
[package]
name = "fetch-burn-flex"
version = "0.0.0"
edition = "2021"

[dependencies]
burn-flex = { version = "=$VERSION", default-features = false }

[workspace]
EOF
  cargo fetch --quiet --manifest-path "$fetch_dir/Cargo.toml"
  crate="$(find_crate)"
fi
if [ -z "$crate" ]; then
  echo "error: burn-flex-$VERSION.crate is neither in $cargo_home/registry/cache nor fetchable" >&2
  exit 1
fi
if ! echo "$SHA256  $crate" | sha256sum --check --status; then
  echo "error: $crate does not have the registry's checksum $SHA256" >&2
  exit 1
fi

work="$(mktemp -d "${TMPDIR:-/tmp}/burn-flex.XXXXXX")"
trap 'rm -rf "$work" "${fetch_dir:-}" "$DEST.new"' EXIT
tar -xzf "$crate" -C "$work"
src="$work/burn-flex-$VERSION"
diff_abs="$PWD/$DIFF"
# `patch` where it is installed, else `git apply` (run in the unpacked crate, outside any repository).
apply() {
  if command -v patch >/dev/null 2>&1; then
    patch --silent --forward -p1 -d "$src" "$@" <"$diff_abs"
  else
    (cd "$src" && GIT_CEILING_DIRECTORIES="$work" git apply -p1 "$@" "$diff_abs")
  fi
}
if command -v patch >/dev/null 2>&1; then check_flag=--dry-run; else check_flag=--check; fi
if ! apply "$check_flag" >/dev/null 2>&1; then
  echo "error: $DIFF does not apply to burn-flex $VERSION" >&2
  apply "$check_flag" >&2 || true
  exit 1
fi
if [ "$CHECK_ONLY" = 1 ]; then
  echo "$DIFF applies to burn-flex $VERSION ($SHA256)"
  exit 0
fi
apply
echo "$stamp_line" >"$src/.patched-from"
# Copied beside the destination, then swapped in by renames, so a build never sees half of it.
rm -rf "$DEST.new" "$DEST.old"
cp -R "$src" "$DEST.new"
[ -e "$DEST" ] && mv "$DEST" "$DEST.old"
mv "$DEST.new" "$DEST"
rm -rf "$DEST.old"
echo "patches/burn-flex: burn-flex $VERSION + $DIFF"
