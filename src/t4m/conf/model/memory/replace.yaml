# SMNet/Trans4Map mem_update: replace (not a Table 5 row): each observed cell keeps linear(latest feature).
defaults: [_base, _self_]

name: replace
