# Sourced by the training scripts: `gen_data NAME...` writes each named data set under data/
# with `minnav gen-data` unless it is there already, always with the same options, so every
# run that names a set trains on the same pairs. Needs B (the minnav binary) and T (threads).
gen_data() {
    local name args
    for name in "$@"; do
        case "$name" in
            cruise256) args=(--seed 12 --count 2000 --width 256 --height 192 --kind sim --cruise-fraction 0.6 --creep-fraction 0.2 --approach-fraction 0.4) ;;
            approach256m) args=(--seed 11 --count 3000 --width 256 --height 192 --kind sim --approach-fraction 0.7 --creep-fraction 0.2) ;;
            mixed256) args=(--seed 1 --count 1500 --width 256 --height 192 --kind mixed) ;;
            creep256) args=(--seed 5 --count 500 --width 256 --height 192 --kind sim --creep-fraction 1.0) ;;
            chairs320) args=(--seed 7 --count 800 --width 320 --height 240 --kind chairs) ;;
            pass256) args=(--seed 13 --count 1200 --width 256 --height 192 --kind sim --pass-fraction 1.0 --creep-fraction 0.3 --cruise-fraction 0.3 --approach-fraction 0.3) ;;
            far256) args=(--seed 14 --count 2000 --width 256 --height 192 --kind sim --far-throw-fraction 0.7 --creep-fraction 0.3 --cruise-fraction 0.4) ;;
            rest256) args=(--seed 15 --count 1500 --width 256 --height 192 --kind sim --resting-fraction 0.7 --creep-fraction 0.3 --cruise-fraction 0.4 --approach-fraction 0.3) ;;
            *) echo "datasets.sh: no data set named $name" >&2; return 1 ;;
        esac
        [ -d "data/$name" ] || "$B" gen-data --out "data/$name" "${args[@]}" --threads "$T"
    done
}
