# Sourced by the scripts that fly many seeds (scripts/bench-seeds.sh,
# scripts/train/closed-loop-pairs.sh): `seed_args ARG...` sets the array `seeds` from seeds (7)
# and half-open ranges (0..100); `minnav_bin ROOT` sets `bin` to $MINNAV or ROOT's release
# binary. Each refuses bad input with the fix and exits 2.
seed_args() {
    seeds=()
    local a s
    for a in "$@"; do
        if [[ $a =~ ^([0-9]+)\.\.([0-9]+)$ ]]; then
            for ((s = BASH_REMATCH[1]; s < BASH_REMATCH[2]; s++)); do seeds+=("$s"); done
        elif [[ $a =~ ^[0-9]+$ ]]; then
            seeds+=("$a")
        else
            echo "bad seed '$a': give a seed (7) or a half-open range (0..100)" >&2
            exit 2
        fi
    done
}
minnav_bin() {
    bin="${MINNAV:-$1/target/release/minnav}"
    [ -x "$bin" ] || { echo "no $bin: build it first (cargo build --release)" >&2; exit 2; }
}
# `todo_seeds FORMAT` sets `todo` to the seeds whose file `printf FORMAT SEED` names is missing or
# empty (their flights are still to fly) and says how many.
todo_seeds() {
    local s
    todo=()
    for s in "${seeds[@]}"; do
        [ -s "$(printf "$1" "$s")" ] || todo+=("$s")
    done
    echo "${#seeds[@]} seeds, ${#todo[@]} to fly, ${JOBS:-$(nproc)} at a time" >&2
}
# `fly_todo SCRIPT ARG...` runs `sh -c SCRIPT ARG...` for each seed of `todo` ({} in SCRIPT is the
# seed), JOBS (default: the number of cores) at a time, and prints the wall time.
fly_todo() {
    local start
    start=$(date +%s)
    if [ ${#todo[@]} -gt 0 ]; then
        printf '%s\n' "${todo[@]}" | xargs -P "${JOBS:-$(nproc)}" -I{} sh -c "$@"
    fi
    echo "wall time: $(($(date +%s) - start)) s" >&2
}
