use acr_controller::model::{hand_eye, random_start, GeometryModel, ModelConfig, ModelRig};
use acr_controller::{run_job, strategy_by_name, JobConfig, StrategyConfig};

fn main() {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    for (name, angle, max_it) in [("acr-d",15.0,30),("acr-b",15.0,60),("acr-d",30.0,30),("acr-b",30.0,60),("acr-d",0.0,30),("acr-b",0.0,60)] {
        let mut its = vec![]; let mut conv = 0; let mut reasons = std::collections::BTreeMap::new(); let mut ratios = vec![]; let mut errs = vec![]; let mut afds=vec![];
        for seed in 0..40u64 {
            let cfg = StrategyConfig { max_iterations: max_it, ..Default::default() };
            let mut s = strategy_by_name(name, &cfg).unwrap();
            let start = random_start(seed + 1000);
            let model = GeometryModel::new(ModelConfig::new(hand_eye(angle, seed), seed), start);
            let d0 = model.error_mm();
            let mut rig = ModelRig::new("m", model);
            let jc = JobConfig { retry_delay_ms: 0, ..JobConfig::after(0) };
            let mut rep = rt.block_on(run_job(&mut rig, "m", s.as_mut(), &jc));
            rig.fill_truth(&mut rep);
            its.push(rep.iterations); if rep.converged {conv+=1;}
            let k = format!("{:?}", rep.stop_reason).split([' ','{']).next().unwrap().to_string();
            *reasons.entry(k).or_insert(0)+=1;
            ratios.push(rep.final_error_mm.unwrap()/d0);
            errs.push(rep.final_error_mm.unwrap()); afds.push(rep.final_afd_px.unwrap_or(f64::NAN));
        }
        let mut s = its.clone(); s.sort();
        errs.sort_by(|a,b|a.partial_cmp(b).unwrap()); ratios.sort_by(|a,b|a.partial_cmp(b).unwrap()); afds.sort_by(|a,b|a.partial_cmp(b).unwrap());
        println!("{name} {angle}: sum {} conv {conv}/40 its median {} min {} max {} reasons {:?} err_mm med {:.3} max {:.3} ratio max {:.3} afd med {:.3}", its.iter().sum::<u32>(), s[20], s[0], s[39], reasons, errs[20], errs[39], ratios[39], afds[20]);
    }
}
